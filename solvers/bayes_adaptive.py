"""Learning while deployed: planning that values what it does not yet know.

The BA-Dec-MDP's state includes the Dirichlet counts; planning with their posterior mean
(*certainty equivalence*, what :func:`solvers.ba_dec_mdp.best_response` does) ignores the value
of information.  A learner deployed from the uniform prior with no separate learning phase then
sees every interaction as risky, avoids them all, learns nothing, and keeps avoiding them: it never
finds out that some are safe.  *Posterior sampling* (PSRL: Strens, 2000; Osband, Russo and Van
Roy, 2013) draws one interaction model from the posterior before each task and best-responds to
it: a context it knows little about is sometimes drawn safe and tried, one it knows to be safe is
used, one it knows to be dangerous is avoided.  The Bayes-adaptive optimum explores only where
exploring pays over the remaining tasks; posterior sampling is a tractable approximation whose
regret is bounded (Osband et al.), while BAMCP (Guez, Silver and Dayan, 2012) searches the
belief tree online.

:class:`DeployedLearner` is the learner of either kind; it keeps its counts from task to task
(each ``reset()`` starts a task and plans it), adding every interacting transition it lives through.
:func:`deploy` runs a sequence of tasks with the true expert and returns each task's record.
"""

from __future__ import annotations

import numpy as np

from solvers import mdp
from solvers.ba_dec_mdp import InteractionCounts, JointModel, JointPolicyAgent
from sortenv.team import OUTCOMES

__all__ = ["PLANNERS", "DeployedLearner", "deploy", "posterior_sample"]

#: how the learner plans each task: the posterior mean (``ce``), a posterior draw (``psrl``), or the
#: posterior mean with a Bayesian exploration bonus on interacting transitions (``beb``)
PLANNERS = ("ce", "psrl", "beb")


def posterior_sample(counts: InteractionCounts, rng: np.random.Generator) -> np.ndarray:
    """One outcome model ``(contexts, 3)`` drawn from the Dirichlet posterior of ``counts``."""
    return np.stack([rng.dirichlet(row) for row in counts.counts + counts.prior])


class DeployedLearner(JointPolicyAgent):
    """A best-response learner deployed task after task, learning the interactions as it goes.

    Args:
        model: the learner's joint planning model (learned weights, penalty, collision cost).
        expert_policy: the expert's learned policy over joint states.
        counts: the counts it starts with (e.g. the uniform prior); copied, then kept across tasks.
        planner: ``"ce"`` plans each task with the posterior mean, ``"psrl"`` with a posterior draw,
            ``"beb"`` with the posterior mean and a reward bonus ``bonus / (1 + n)`` on an interacting
            transition whose context has ``n`` counted outcomes (BEB: Kolter and Ng, 2009,
            "Near-Bayesian exploration in polynomial time", which is within epsilon of the Bayes-optimal
            policy on all but a polynomial number of steps for ``bonus`` about ``2 H^2``, ``H`` the horizon).
        rng: the generator of the posterior draws.
        bonus: BEB's bonus, in units of the normalised reward (one action = 1).
    """

    def __init__(self, model: JointModel, expert_policy: np.ndarray, counts: InteractionCounts, *, planner: str,
                 rng: np.random.Generator, epsilon: float = 1e-4, bonus: float = 20.0):
        if planner not in PLANNERS:
            raise ValueError(f"planner={planner!r} is invalid: allowed {list(PLANNERS)}")
        if not isinstance(rng, np.random.Generator):
            raise ValueError(f"rng must be a numpy Generator, got {type(rng).__name__}")
        if not np.isfinite(bonus) or bonus < 0:
            raise ValueError(f"bonus={bonus!r} is invalid: a finite number >= 0")
        self.model, self.expert_policy, self.planner, self.rng, self.epsilon, self.bonus = (
            model, np.asarray(expert_policy), planner, rng, epsilon, float(bonus))
        self.counts = InteractionCounts(counts.counts.copy(), counts.prior)
        self.tasks = 0
        self._V = None
        super().__init__(model.team, np.zeros(model.team.n_states, dtype=np.int64), role="learner")

    def plan_model(self) -> np.ndarray:
        """The outcome model this task is planned with."""
        return self.counts.mean() if self.planner == "ce" else posterior_sample(self.counts, self.rng)

    def reset(self) -> None:
        """Start a task: plan it with the counts gathered so far."""
        P, R = self.model.best_response_mdp(self.expert_policy, self.plan_model())
        if self.planner == "beb":
            R = R + self._bonus()
        sol = mdp.value_iteration(P, R, discount=self.model.discount, epsilon=self.epsilon, V0=self._V)
        self.policy, self._V = sol.policy, sol.V
        self.tasks += 1

    def _bonus(self) -> np.ndarray:
        """``(S, A)``: BEB's bonus on each interacting (state, learner action) under the expert's policy."""
        team = self.team
        S = team.n_states
        ctx = team.contexts(np.arange(S)[:, None], self.expert_policy[:, None], np.arange(team.n_actions)[None, :])
        n = self.counts.counts.sum(axis=1)
        out = np.where(ctx >= 0, self.bonus / (1.0 + n[np.maximum(ctx, 0)]), 0.0)
        out[team.terminal] = 0.0
        return out

    def observe(self, prev_infos, actions, infos) -> None:
        s = prev_infos["expert"]["state"]
        aE, aL = actions["expert"], actions["learner"]
        if self.team.interacting(s, aE, aL):
            self.counts.update(self.team.context(s, aE, aL), OUTCOMES.index(infos["expert"]["collision"]))


def deploy(env, expert, learner: DeployedLearner, *, tasks: int, seed: int) -> list[dict]:
    """``tasks`` team runs in a row (the learner keeps what it learned); task ``k`` uses env seed ``seed + k``."""
    from solvers.evaluate import run_team

    if tasks < 1:
        raise ValueError(f"tasks={tasks} is invalid: expected at least 1")
    out = []
    for k in range(tasks):
        rec = run_team(env, expert, learner, seed=seed + k)
        rec["interacting_counted"] = float(learner.counts.counts.sum())
        out.append(rec)
    return out

