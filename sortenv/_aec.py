"""PettingZoo's AEC conversion of the suite's parallel envs, refusing a bad action when it is given.

``pettingzoo.utils.conversions.parallel_to_aec`` stores each agent's action until the last
agent of the cycle has acted and only then calls the parallel ``step``, so an invalid action of
the first agent would raise only at the second agent's ``step()``, blamed on the wrong call.
:class:`CheckedAEC` asks the parallel env's ``check_action(agent, action)`` at once and raises
there, before anything is stored.
"""

from __future__ import annotations

from pettingzoo.utils.conversions import parallel_to_aec_wrapper

__all__ = ["CheckedAEC"]


class CheckedAEC(parallel_to_aec_wrapper):
    """The AEC view of a parallel env that has ``check_action(agent, action)`` (raises ``ValueError``)."""

    def __init__(self, parallel_env):
        if not callable(getattr(parallel_env, "check_action", None)):
            raise TypeError(f"{type(parallel_env).__name__} has no check_action(agent, action) to validate actions with")
        super().__init__(parallel_env)

    def step(self, action):
        if not hasattr(self, "agent_selection"):
            raise RuntimeError("step() called before reset(); call reset() first")
        agent = self.agent_selection
        if not (self.terminations[agent] or self.truncations[agent]):
            self.env.check_action(agent, action)
        super().step(action)
