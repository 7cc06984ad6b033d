"""Registers BallSort's environments the moment Gymnasium is imported.

Gymnasium 1.x no longer loads the ``gymnasium.envs`` entry-point group by itself, so
``gymnasium.make("BallSort-v0")`` in a fresh interpreter would not find the id.  The wheel
installs ``ballsort-gymnasium-plugin.pth``, which imports this tiny module at start-up; it
adds a one-shot import hook that, right after ``gymnasium`` finishes importing, calls every
entry point of that group (BallSort's registers ids by string entry points, so nothing of
``sortenv`` beyond its registration module and nothing of MuJoCo is imported).
This module imports only the standard library, so start-up stays cheap.
"""

import importlib.abc
import importlib.util
import sys
import warnings


def _load_plugins() -> None:
    from importlib.metadata import entry_points

    for ep in entry_points(group="gymnasium.envs"):
        try:
            ep.load()()
        except Exception as exc:  # a broken plugin must not break `import gymnasium`
            warnings.warn(f"gymnasium.envs plugin {ep.name!r} failed to register: {exc!r}", stacklevel=2)


class _GymnasiumHook(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name != "gymnasium":
            return None
        sys.meta_path.remove(self)
        spec = importlib.util.find_spec(name)
        if spec is None or spec.loader is None or not hasattr(spec.loader, "exec_module"):
            return spec
        exec_module = spec.loader.exec_module

        def exec_then_register(module):
            exec_module(module)
            _load_plugins()

        spec.loader.exec_module = exec_then_register
        return spec


def install() -> None:
    if "gymnasium" in sys.modules:
        _load_plugins()
    elif not any(isinstance(f, _GymnasiumHook) for f in sys.meta_path):
        sys.meta_path.insert(0, _GymnasiumHook())
