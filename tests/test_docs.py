"""The README cannot drift: its tables are the generated ones, its code runs, and CI runs
the README's test command."""

import re
import subprocess
import sys
from pathlib import Path

import pytest

from sortenv.docs import all_tables

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()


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
    assert main_cmd.startswith("bash scripts/setup.sh && python -m benchmarks.")
    assert (ROOT / "benchmarks" / (main_cmd.split("benchmarks.")[1].split()[0] + ".py")).exists()


@pytest.mark.parametrize("index", range(len(re.findall(r"```python\n", README))))
def test_readme_python_examples_run(index):
    code = re.findall(r"```python\n(.*?)```", README, re.S)[index]
    out = subprocess.run([sys.executable, "-c", "import sortenv\n" + code], capture_output=True, text=True,
                         cwd=ROOT, timeout=120)
    assert out.returncode == 0, out.stderr
