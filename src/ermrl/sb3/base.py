"""What every ermrl.sb3 algorithm does for ermrl's buffers (the AN2N ones: an2n.py; PER's and
LAP's: prioritized.py)."""

from __future__ import annotations

import inspect
from typing import TYPE_CHECKING, Any, ClassVar

from ermrl.sb3.adapter import ErmrlReplayBuffer
from ermrl.sb3.options import OptionError, unknown

if TYPE_CHECKING:  # a mixin in front of SB3's algorithms: the type checker sees their attributes
    from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm as _Algorithm
else:
    _Algorithm = object


class _Ermrl(_Algorithm):
    """Picks its default buffer, names itself to ermrl's buffers (with what it serves), tells them
    t/T before each update and the schedule when learn() begins, and refuses a misspelt option
    or a bad buffer option before SB3 builds anything."""

    default_buffer: type[ErmrlReplayBuffer]
    serves: ClassVar[dict[str, Any]] = {}  # more constructor arguments for ermrl's buffers

    def __init__(self, policy: Any, env: Any, *args: Any, **kwargs: Any) -> None:
        unknown(type(self).__name__, kwargs, self._option_names(),
                takes=f"the arguments of SB3's {self._sb3_class().__name__} and ermrl's own")
        kwargs.setdefault("replay_buffer_class", self.default_buffer)
        cls = kwargs["replay_buffer_class"]
        if isinstance(cls, type) and issubclass(cls, ErmrlReplayBuffer):
            cls.checked_options(self._buffer_kwargs(kwargs.get("replay_buffer_kwargs") or {},
                                                    kwargs.get("n_steps", 1)),
                                kwargs.get("batch_size"))
        super().__init__(policy, env, *args, **kwargs)

    def _buffer_kwargs(self, given: dict[str, Any], n_steps: int) -> dict[str, Any]:
        """SB3 sets n-step returns up only for its own buffer (`n_steps=` of the algorithm);
        ermrl's buffers take them from it too, unless replay_buffer_kwargs says otherwise."""
        if n_steps == 1:
            return given
        if given.get("n_steps", n_steps) != n_steps:
            raise OptionError(f"{type(self).__name__}: n_steps={n_steps} and replay_buffer_kwargs' "
                              f"n_steps={given['n_steps']} differ; give one of them")
        return {**given, "n_steps": n_steps}

    @classmethod
    def _sb3_class(cls) -> type:
        return next(c for c in cls.__mro__ if c.__module__.startswith("stable_baselines3"))

    @classmethod
    def _option_names(cls) -> list[str]:
        """The keyword arguments of ours and of the SB3 class under them."""
        names: list[str] = []
        for c in cls.__mro__:
            if (init := c.__dict__.get("__init__")) is not None:
                names += [p.name for p in inspect.signature(init).parameters.values()
                          if p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY)
                          and p.name not in ("self", "policy", "env")]
            if c is cls._sb3_class():
                return names
        return names

    def _setup_model(self) -> None:
        cls = self.replay_buffer_class
        if cls is None or not issubclass(cls, ErmrlReplayBuffer):
            super()._setup_model()
            return
        self.replay_buffer_kwargs = {**self._buffer_kwargs(self.replay_buffer_kwargs, self.n_steps),
                                     **self.serves, "algorithm": type(self).__name__}
        # SB3 warns that a custom buffer ignores n_steps; this one has just been given it.
        n_steps, self.n_steps = self.n_steps, 1
        try:
            super()._setup_model()
        finally:
            self.n_steps = n_steps

    def learn(self, total_timesteps: int, *args: Any, **kwargs: Any) -> Any:
        # SB3's TD3/SAC/DDPG name their TensorBoard run after themselves ("TD3_1"); ours are
        # named after their own class, unless the caller names it (tb_log_name is learn's
        # fourth parameter).
        if len(args) < 3:
            kwargs.setdefault("tb_log_name", type(self).__name__)
        return super().learn(total_timesteps, *args, **kwargs)

    def _setup_learn(self, total_timesteps: int, *args: Any, **kwargs: Any) -> Any:
        out = super()._setup_learn(total_timesteps, *args, **kwargs)
        if isinstance(self.replay_buffer, ErmrlReplayBuffer):
            self.replay_buffer.start_learning(self.learning_starts, self._total_timesteps)
        return out

    def train(self, gradient_steps: int, batch_size: int = 100) -> None:
        if isinstance(self.replay_buffer, ErmrlReplayBuffer):
            self.replay_buffer.progress = 1.0 - self._current_progress_remaining
        super().train(gradient_steps, batch_size)
