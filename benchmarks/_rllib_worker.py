"""One RLlib PPO run on the two-robot team env, in RLlib's own Python environment.

Run by ``benchmarks/rllib_team.py`` under the interpreter of a separate venv
(``scripts/rllib_venv.sh``: ray[rllib] 2.61 pins gymnasium 1.2.2, BallSort needs >= 1.4), with the
checkout on ``PYTHONPATH``.  It imports BallSort's env and expert (``sortenv``, ``solvers``: they
import and step under gymnasium 1.2.2) and, inside :func:`train`, Ray; the rest of this module (the
masked view of the env, the one-hot codec, the spec and result checks) needs no Ray, so the
suite's tests import it from the main environment.

Usage: ``python _rllib_worker.py SPEC.json RESULT.json``

**The env RLlib sees.**  :class:`MaskedTeamEnv` is the two-robot discrete env
(:func:`sortenv.discrete_team_v0.parallel_env`) with each robot's observation as the dict RLlib's
action-masking module reads (``ray.rllib.examples.rl_modules.classes.action_masking_rlm``):
``"observations"``, the one-hot of every field of the robot's ``MultiDiscrete`` observation
(:class:`OneHot`), and ``"action_mask"``, the env's own ``info[agent]["action_mask"]`` as float.
The module adds ``log(mask)`` (clamped) to the logits, so a masked action is never sampled; the
team env itself refuses only actions out of range or of the wrong type, not an action the mask
forbids, so :class:`MaskedTeamEnv` refuses one with a
``ValueError`` and a run that ever sampled one fails (RLlib's env pre-check, which steps
unmasked random actions, is therefore switched off).  RLlib wraps it in its own
``ParallelPettingZooEnv``.

**Modes.**  ``"learner"``: both agents are in the env; ``"expert"`` is mapped to
:class:`ExpertRLModule` (the true expert, :class:`solvers.agents.ExpertAgent`, on the fields decoded
from the one-hot; not trained: ``policies_to_train=["learner"]``, as RLlib's heuristic-opponent
examples do it), ``"learner"`` to a PPO action-masking module.  ``"both"``: each robot has its own
PPO action-masking module, both trained on the team reward.

**Evaluation.**  Every ``curve_every`` env steps (and before training) the greedy policy (argmax of
the masked logits: :class:`ModuleAgent`) plays ``curve_episodes`` episodes on the first evaluation
seeds, with :func:`solvers.evaluate.run_team` (the loop the reference agents are evaluated with).
At the end the algorithm is saved, each trained module is restored from that checkpoint
(``RLModule.from_checkpoint``) and evaluated on all the evaluation seeds; the expert alone (an
idle learner) is run on the same seeds too, so the caller can check that this venv's env
reproduces its own reference runs.

``SPEC.json``: ``format`` = ``"ballsort-rllib-run"``, ``version`` = 1, ``key``, ``mode``, ``seed``,
``budget`` (env steps), ``task`` (:meth:`sortenv.task.TaskConfig.to_dict`), ``eval_seeds``,
``curve_episodes``, ``curve_every``, ``ppo`` (the keys of :data:`PPO_KEYS`), ``checkpoint``
(folder).  ``RESULT.json`` (written atomically): the curve, the final runs and their summary, the
expert-alone runs, timings, env steps, versions.
"""

from __future__ import annotations

import json
import os
import sys
import time
from typing import Any

import numpy as np

from solvers.agents import IdleAgent
from solvers.evaluate import summarise_team_runs
from sortenv._io import write_json_atomic

FORMAT = "ballsort-rllib-run"
VERSION = 1
MODES = ("learner", "both")
AGENTS = ("expert", "learner")
#: PPO settings a spec's "ppo" must give, exactly these (RLlib's names for PPOConfig.training, and the
#: hidden layers of the policy and value networks); benchmarks/rllib_team.py chooses their values
PPO_KEYS = ("train_batch_size_per_learner", "minibatch_size", "num_epochs", "lr", "gamma", "lambda_", "entropy_coeff",
            "clip_param", "vf_clip_param", "vf_loss_coeff", "fcnet_hiddens")


# ----------------------------------------------------------------------------- the env RLlib sees (no Ray)
class OneHot:
    """One-hot code of ``MultiDiscrete`` fields (``radices``): ``encode(fields) -> (sum radices,)``
    float32 with one 1 per field; ``decode`` is its inverse on a batch ``(n, sum radices)``."""

    def __init__(self, radices):
        self.radices = np.asarray(radices, dtype=np.int64)
        if self.radices.ndim != 1 or self.radices.size == 0 or (self.radices < 1).any():
            raise ValueError(f"radices {self.radices.tolist()} are invalid: expected a non-empty list of integers >= 1")
        self.offsets = np.concatenate([[0], np.cumsum(self.radices)[:-1]])
        self.size = int(self.radices.sum())

    def encode(self, fields) -> np.ndarray:
        f = np.asarray(fields, dtype=np.int64).ravel()
        if f.shape != self.radices.shape or (f < 0).any() or (f >= self.radices).any():
            raise ValueError(f"fields {f.tolist()} do not fit the radices {self.radices.tolist()}")
        out = np.zeros(self.size, dtype=np.float32)
        out[self.offsets + f] = 1.0
        return out

    def decode(self, onehots) -> np.ndarray:
        x = np.asarray(onehots, dtype=np.float32)
        if x.ndim != 2 or x.shape[1] != self.size:
            raise ValueError(f"one-hot batch has shape {x.shape}: expected (n, {self.size})")
        return np.stack([x[:, o:o + r].argmax(axis=1) for o, r in zip(self.offsets, self.radices)], axis=1)


def masked_space(env):
    """The per-agent observation space of :class:`MaskedTeamEnv` over the team env ``env``."""
    from gymnasium import spaces

    n = int(env.observation_space("expert").nvec.sum())
    A = int(env.action_space("expert").n)
    return spaces.Dict({"observations": spaces.Box(0.0, 1.0, (n,), np.float32),
                        "action_mask": spaces.Box(0.0, 1.0, (A,), np.float32)})


def masked_observation(code: OneHot, fields, mask) -> dict[str, np.ndarray]:
    return {"observations": code.encode(fields), "action_mask": np.asarray(mask, dtype=np.float32)}


def model_mask(team, agent: str, fields) -> np.ndarray:
    """``agent``'s action mask read from the model for its own observation ``fields`` (the learner's
    fields are in its own order: own robot first)."""
    f = np.asarray(fields, dtype=np.int64)
    s = int(team.codec.encode(*(f if agent == "expert" else f[team.swap_roles]).tolist()))
    return team.action_masks[AGENTS.index(agent), s]


class MaskedTeamEnv:
    """The two-robot discrete env with dict observations for RLlib's action-masking module (see the
    module docstring).  PettingZoo Parallel API; an action outside ``agent``'s mask raises
    ``ValueError``."""

    metadata = {"name": "ballsort_discrete_team_masked_v0", "render_modes": [], "is_parallelizable": True}

    def __init__(self, config=None, *, model=None):
        from sortenv.discrete_team_v0 import parallel_env

        self.env = parallel_env(config, model=model)
        self.config = self.env.config
        self.possible_agents = list(self.env.possible_agents)
        self.agents: list[str] = []
        self.code = OneHot(self.env.observation_space("expert").nvec)
        space = masked_space(self.env)
        self.observation_spaces = {a: space for a in self.possible_agents}
        self.action_spaces = {a: self.env.action_space(a) for a in self.possible_agents}
        self.render_mode = None
        self._masks: dict[str, np.ndarray] = {}

    def observation_space(self, agent):
        return self.observation_spaces[agent]

    def action_space(self, agent):
        return self.action_spaces[agent]

    def _wrap(self, obs, infos):
        self._masks = {a: infos[a]["action_mask"] for a in obs}
        return {a: masked_observation(self.code, obs[a], infos[a]["action_mask"]) for a in obs}

    def reset(self, seed=None, options=None):
        obs, infos = self.env.reset(seed=seed, options=options)
        self.agents = list(self.env.agents)
        return self._wrap(obs, infos), infos

    def step(self, actions):
        for a in self.possible_agents:
            if a in actions and a in self._masks:
                act = int(np.asarray(actions[a]).item())
                if not (0 <= act < len(self._masks[a]) and self._masks[a][act]):
                    legal = [f"{i}={self.env.task.actions[i]}" for i in np.flatnonzero(self._masks[a])]
                    raise ValueError(f"agent {a!r} chose action {act}, which its action mask forbids here "
                                     f"(legal: {', '.join(legal)}): the policy's masking is broken")
        obs, rew, term, trunc, infos = self.env.step({a: int(np.asarray(v).item()) for a, v in actions.items()})
        self.agents = list(self.env.agents)
        return self._wrap(obs, infos), rew, term, trunc, infos

    def state(self):
        return self.env.state()

    def close(self):
        self.env.close()


# ----------------------------------------------------------------------------- spec and result checks (no Ray)
def check_spec(spec: Any) -> dict:
    """``spec`` if it is a valid run spec, else ``ValueError`` naming the field and what is allowed."""
    if not isinstance(spec, dict):
        raise ValueError(f"the run spec is a {type(spec).__name__}: expected a JSON object")
    if spec.get("format") != FORMAT or spec.get("version") != VERSION:
        raise ValueError(f"the run spec has format {spec.get('format')!r} version {spec.get('version')!r}: "
                         f"expected {FORMAT!r} version {VERSION}")
    need = {"key": str, "mode": str, "seed": int, "budget": int, "task": dict, "eval_seeds": list,
            "curve_episodes": int, "curve_every": int, "ppo": dict, "checkpoint": str}
    for k, t in need.items():
        if not isinstance(spec.get(k), t) or isinstance(spec.get(k), bool):
            raise ValueError(f"run spec field {k!r} is {spec.get(k)!r}: expected a {t.__name__}")
    if spec["mode"] not in MODES:
        raise ValueError(f"run spec mode {spec['mode']!r} is invalid: allowed {', '.join(MODES)}")
    if spec["budget"] < 1 or spec["curve_every"] < 1:
        raise ValueError(f"run spec budget={spec['budget']} and curve_every={spec['curve_every']} must be >= 1")
    if not spec["eval_seeds"] or not all(isinstance(s, int) for s in spec["eval_seeds"]):
        raise ValueError("run spec eval_seeds must be a non-empty list of integers")
    if not 1 <= spec["curve_episodes"] <= len(spec["eval_seeds"]):
        raise ValueError(f"run spec curve_episodes={spec['curve_episodes']} must be in 1..{len(spec['eval_seeds'])} "
                         "(the curve seeds are the first evaluation seeds)")
    if set(spec["ppo"]) != set(PPO_KEYS):
        raise ValueError(f"run spec ppo has keys {sorted(spec['ppo'])}: expected exactly {sorted(PPO_KEYS)}")
    return spec


# ----------------------------------------------------------------------------- Ray / RLlib part
def _modules():
    """The RLModule classes (defined here so that importing this module needs no Ray)."""
    import torch
    from ray.rllib.core.columns import Columns
    from ray.rllib.core.rl_module.rl_module import RLModule

    class ExpertRLModule(RLModule):
        """The true expert (:class:`solvers.agents.ExpertAgent`) as a fixed RLModule: decodes the
        one-hot fields and plays the expert's action; never trained."""

        def setup(self):
            from solvers.agents import ExpertAgent
            from sortenv.task import TaskConfig
            from sortenv.team import TeamModel

            tc = TaskConfig.from_dict(self.model_config["task"])
            self.expert = ExpertAgent(tc)
            self.code = OneHot(TeamModel(tc).codec.radices)

        def _forward_inference(self, batch, **kwargs):
            x = batch[Columns.OBS]["observations"]
            x = x.detach().cpu().numpy() if isinstance(x, torch.Tensor) else np.asarray(x)
            return {Columns.ACTIONS: self.expert.act_many(self.code.decode(x))}

        def _forward_exploration(self, batch, **kwargs):
            return self._forward_inference(batch, **kwargs)

        def _forward_train(self, batch, **kwargs):
            raise NotImplementedError("the expert is not trained: keep it out of policies_to_train")

    return ExpertRLModule


class ModuleAgent:
    """A trained PPO action-masking module as a :class:`solvers.agents.TeamAgent`: the greedy action
    (argmax of the masked logits) for ``agent``'s observation fields; the mask is read from the model."""

    def __init__(self, module, team, agent: str):
        self.module, self.team, self.agent = module, team, agent
        self.code = OneHot(team.codec.radices)

    def act(self, fields) -> int:
        import torch
        from ray.rllib.core.columns import Columns

        mask = model_mask(self.team, self.agent, fields)
        obs = masked_observation(self.code, fields, mask)
        batch = {Columns.OBS: {k: torch.from_numpy(v)[None] for k, v in obs.items()}}
        with torch.no_grad():
            logits = self.module.forward_inference(batch)[Columns.ACTION_DIST_INPUTS][0]
        a = int(torch.argmax(logits))
        if not mask[a]:
            raise ValueError(f"{self.agent}'s greedy action {a} is outside its mask {mask.tolist()}")
        return a


def _versions() -> dict:
    import importlib.metadata as md
    import platform

    out = {"python": platform.python_version()}
    for name in ("ray", "torch", "gymnasium", "pettingzoo", "numpy"):
        out[name] = md.version(name)
    return out


def train(spec: dict, result_path: str, log=print) -> dict:
    """Train one run of ``spec`` (see the module docstring) and write its result."""
    import torch

    torch.set_num_threads(1)
    import ray
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.rllib.core.rl_module.multi_rl_module import MultiRLModuleSpec
    from ray.rllib.core.rl_module.rl_module import RLModule, RLModuleSpec
    from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv
    from ray.rllib.examples.rl_modules.classes.action_masking_rlm import ActionMaskingTorchRLModule
    from ray.rllib.utils.metrics import NUM_ENV_STEPS_SAMPLED_LIFETIME
    from ray.tune.registry import register_env

    from solvers.agents import ExpertAgent
    from solvers.evaluate import run_team
    from sortenv.discrete_team_v0 import parallel_env
    from sortenv.task import TaskConfig
    from sortenv.team import TeamModel

    check_spec(spec)
    t_start = time.perf_counter()
    tc = TaskConfig.from_dict(spec["task"])
    team = TeamModel(tc)
    expert = ExpertAgent(tc)
    ppo = spec["ppo"]
    trained = ["learner"] if spec["mode"] == "learner" else ["expert", "learner"]

    ray.init(num_cpus=1, include_dashboard=False, log_to_driver=False, object_store_memory=80 * 1024 * 1024,
             configure_logging=True, logging_level="ERROR")
    register_env("ballsort_team_masked", lambda cfg: ParallelPettingZooEnv(
        MaskedTeamEnv(TaskConfig.from_dict(cfg["task"]))))
    space = masked_space(parallel_env(tc, model=team))
    ppo_spec = RLModuleSpec(module_class=ActionMaskingTorchRLModule, observation_space=space,
                            action_space=team_action_space(team),
                            model_config={"fcnet_hiddens": list(ppo["fcnet_hiddens"]), "fcnet_activation": "tanh",
                                          "head_fcnet_hiddens": [], "vf_share_layers": False})
    specs = {a: ppo_spec for a in trained}
    if spec["mode"] == "learner":
        specs["expert"] = RLModuleSpec(module_class=_modules(), observation_space=space,
                                       action_space=team_action_space(team), model_config={"task": spec["task"]})
    train_kw = {k: v for k, v in ppo.items() if k != "fcnet_hiddens"}
    config = (PPOConfig()
              # RLlib's env pre-check steps actions drawn from the whole action space (no mask), which
              # MaskedTeamEnv refuses: it is switched off, and every action of training is checked instead
              .environment("ballsort_team_masked", env_config={"task": spec["task"]}, disable_env_checking=True)
              .env_runners(num_env_runners=0, num_envs_per_env_runner=1)
              .learners(num_learners=0)
              .training(**train_kw)
              .multi_agent(policies=set(AGENTS), policy_mapping_fn=lambda agent_id, *a, **k: agent_id,
                           policies_to_train=trained)
              .rl_module(rl_module_spec=MultiRLModuleSpec(rl_module_specs=specs))
              .debugging(seed=spec["seed"]))
    algo = config.build_algo()
    seeds = spec["eval_seeds"]
    curve_seeds = seeds[:spec["curve_episodes"]]
    penv = parallel_env(tc, model=team)

    def pair(get):
        e = ModuleAgent(get("expert"), team, "expert") if spec["mode"] == "both" else expert
        return e, ModuleAgent(get("learner"), team, "learner")

    def evaluate(get, which) -> list[dict]:
        e, learner = pair(get)
        return [run_team(penv, e, learner, seed=s) for s in which]

    curve, steps, it, train_s, eval_s = [], 0, 0, 0.0, 0.0
    next_point = 0
    while True:
        if steps >= next_point:
            t0 = time.perf_counter()
            runs = evaluate(algo.get_module, curve_seeds)
            eval_s += time.perf_counter() - t0
            curve.append({"steps": steps, "iteration": it, "train_seconds": train_s} | summarise_team_runs(runs))
            log(f"  {spec['mode']} seed {spec['seed']}: {steps:>8,} env steps, greedy {curve[-1]['time_mean']:.1f} s, "
                f"{curve[-1]['correct_mean']:.2f} correct, {curve[-1]['finished']}/{len(runs)} finished")
            next_point = (steps // spec["curve_every"] + 1) * spec["curve_every"]
        if steps >= spec["budget"]:
            break
        t0 = time.perf_counter()
        result = algo.train()
        train_s += time.perf_counter() - t0
        it += 1
        steps = int(result[NUM_ENV_STEPS_SAMPLED_LIFETIME])
    if curve[-1]["steps"] != steps:
        raise AssertionError("the last curve point must be at the end of training")
    ckpt = os.path.abspath(spec["checkpoint"])
    algo.save_to_path(ckpt)
    restored = {a: RLModule.from_checkpoint(os.path.join(ckpt, "learner_group", "learner", "rl_module", a))
                for a in trained}
    algo.stop()
    ray.shutdown()
    t0 = time.perf_counter()
    final = evaluate(restored.__getitem__, seeds)
    final_eval_s = time.perf_counter() - t0
    alone = [run_team(penv, expert, IdleAgent(tc_noop(team)), seed=s) for s in seeds]
    res = {"format": FORMAT, "version": VERSION, "key": spec["key"], "mode": spec["mode"], "seed": spec["seed"],
           "trained": trained, "env_steps": steps, "iterations": it, "train_seconds": train_s,
           "curve_eval_seconds": eval_s, "final_eval_seconds": final_eval_s,
           "wall_seconds": time.perf_counter() - t_start, "curve": curve, "final_runs": final,
           "final": summarise_team_runs(final),
           "expert_alone_runs": alone, "checkpoint": ckpt, "versions": _versions(),
           "ballsort_from": os.path.dirname(os.path.dirname(os.path.abspath(sys.modules["sortenv"].__file__)))}
    write_json_atomic(result_path, res)
    return res


def team_action_space(team):
    from gymnasium import spaces

    return spaces.Discrete(int(team.n_actions))


def tc_noop(team) -> int:
    return int(team.task.NOOP)


def main(argv: list[str]) -> int:
    if len(argv) != 2:
        print("usage: python _rllib_worker.py SPEC.json RESULT.json", file=sys.stderr)
        return 2
    with open(argv[0]) as fh:
        spec = json.load(fh)
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    train(spec, argv[1], log=lambda m: print(m, flush=True))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
