import os

from ermrl.threads import single_thread_defaults

# One thread per test process keeps runs reproducible and CI's two cores shared fairly; the same
# defaults `ermrl train` sets.
single_thread_defaults()
os.environ.setdefault("JAX_PLATFORMS", "cpu")
