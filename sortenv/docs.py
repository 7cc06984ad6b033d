"""Markdown tables of the spaces and rewards, generated from the task and the spaces, so the
README cannot drift (``tests/test_docs.py`` checks the README holds exactly these tables)."""

from __future__ import annotations

from sortenv.task import ACTION_RULES, Task, TaskConfig


def _table(header, rows) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return "\n".join(lines)


def observation_table(config: TaskConfig | None = None) -> str:
    """``BallSort-v0`` observation fields (``MultiDiscrete``), from the env's own space."""
    from sortenv.discrete_solo import BallSortEnv

    env = BallSortEnv(config)
    t = env.task
    values = {"location": t.locations, "arm": t.arm_positions, "held": t.held_items}
    rows = []
    for i, (name, n) in enumerate(zip(env.model.codec.names, env.observation_space.nvec)):
        v = values.get(name)
        if v:
            meaning = ", ".join(f"{k}={x}" for k, x in enumerate(v))
        elif name == "transit":
            meaning = f"0..{n - 1} steps still to go en route (at most `drive_steps` - 1)"
        else:
            meaning = f"0..{n - 1} balls"
        rows.append((i, f"`{name}`", n, meaning))
    return _table(("index", "field", "values", "meaning"), rows)


def team_observation_table(config: TaskConfig | None = None) -> str:
    """Per-agent observation of the two-robot env."""
    F = Task(config).team_fields
    own = {"location_E": "own location", "arm_E": "own arm", "held_E": "own held", "location_L": "other's location",
           "arm_L": "other's arm", "held_L": "other's held", "lock": "steps the arms stay locked",
           "transit_E": "own steps to go en route", "transit_L": "other's steps to go en route"}
    rows = [(i, own.get(n, f"balls left ({n[5:]})"), r) for i, (n, r) in enumerate(zip(F.names, F.radices))]
    return _table(("index", "field", "values"), rows)


def action_table(config: TaskConfig | None = None) -> str:
    t = Task(config)
    rows = []
    for a, (name, kind) in enumerate(zip(t.actions, t.action_kinds)):
        pre, eff = ACTION_RULES[kind]
        rows.append((a, f"`{name}`", pre, eff, f"{t.durations[a]:g}"))
    return _table(("action", "name", "precondition", "effect", "seconds"), rows)


def reward_table(config: TaskConfig | None = None) -> str:
    t = Task(config)
    rows = []
    for k, name in enumerate(t.features):
        if name == "ActionPenalty":
            when = "any action but noop (en route nothing fires)"
        else:
            i, j = divmod(int((t.sort_feature == k).argmax()), t.n_colors)
            when = f"drop a {t.colors[i]} ball while at the {t.colors[j]} bin"
        rows.append((f"`{name}`", when, f"{t.weights[k]:g}"))
    return _table(("feature", "fires on (state, intended action)", "true weight"), rows)


def all_tables(config: TaskConfig | None = None) -> dict[str, str]:
    return {"observation": observation_table(config), "team_observation": team_observation_table(config),
            "actions": action_table(config), "rewards": reward_table(config)}


if __name__ == "__main__":
    for name, text in all_tables().items():
        print(f"<!-- {name} -->\n{text}\n")
