"""The README cannot drift: its tables are the generated ones, each Python snippet runs as written
from outside the checkout (on the installed package) and prints what the README shows after it,
and CI runs the README's test command."""

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from sortenv.docs import all_tables

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()
#: a ```python block, optionally followed by the ```text block of what it prints
SNIPPET = re.compile(r"```python\n(.*?)```\n(?:\n?```text\n(.*?)```)?", re.S)


@pytest.mark.parametrize("name", sorted(all_tables()))
def test_readme_tables_are_generated_from_the_spaces(name):
    m = re.search(rf"<!-- table:{name} -->\n(.*?)\n<!-- /table -->", README, re.S)
    assert m, f"README has no table:{name} block"
    assert m.group(1).strip() == all_tables()[name].strip(), f"regenerate with: python -m sortenv.docs ({name})"


def test_ci_runs_the_readme_test_command():
    block = re.search(r"```bash\n# the main job\n(.*?)\n# the tests\n(.*?)\n```", README, re.S)
    assert block, "README lost its two set-up commands"
    test_cmd = block.group(2).strip()
    ci = (ROOT / ".ci" / "run").read_text()
    assert test_cmd in ci.splitlines(), f".ci/run must run the README's test command {test_cmd!r}"
    main_cmd = block.group(1).strip()
    assert main_cmd.startswith("bash scripts/setup.sh && ")


def test_every_snippet_shows_its_imports():
    for code, _ in SNIPPET.findall(README):
        first = next(line for line in code.splitlines() if line.strip() and not line.startswith("#"))
        assert first.startswith(("import ", "from ")), f"a README snippet starts without its imports:\n{code}"


@pytest.mark.parametrize("index", range(len(SNIPPET.findall(README))))
def test_readme_python_examples_run_as_written_and_print_what_the_readme_shows(index, tmp_path):
    code, shown = SNIPPET.findall(README)[index]
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env.setdefault("MUJOCO_GL", "egl")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path, env=env,
                         timeout=300)
    assert out.returncode == 0, out.stderr
    if shown:
        assert out.stdout.strip() == shown.strip(), f"the snippet printed\n{out.stdout}\nthe README shows\n{shown}"
