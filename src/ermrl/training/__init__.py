"""One run: the step engine, the session around it, envs, evaluation, checkpoints."""
