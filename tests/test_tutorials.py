"""The tutorials under docs/tutorials run as written.

Each page's ```python blocks are joined, in order, into scripts: a block whose first line is ``# <name>.py`` goes
to the file of that name (the page tells the reader to save it), every other block to ``tutorial.py``. Blocks
fenced otherwise (```bash, ```text) do not run. The scripts run in subprocesses, one after the other; each must
exit 0, and together they must print every line of the page's ```text blocks (the output it shows), except the
simulator's rewards (``tensor(...)`` lines), whose last digits depend on the CPU.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
TUTORIALS = ROOT / "docs" / "tutorials"

pytestmark = pytest.mark.slow

PYTHON_BLOCK = re.compile(r"^```python\n(.*?)^```", re.S | re.M)
TEXT_BLOCK = re.compile(r"^```text\n(.*?)^```", re.S | re.M)
FILE_NAME = re.compile(r"# ([\w-]+\.py)\n")


def scripts(page: Path) -> dict[str, str]:
    """``{file name: source}`` of ``page``'s python blocks, in the order the files first appear."""
    files: dict[str, str] = {}
    for block in PYTHON_BLOCK.findall(page.read_text()):
        named = FILE_NAME.match(block)
        name = named.group(1) if named else "tutorial.py"
        files[name] = files.get(name, "") + block + "\n"
    return files


def shown_lines(page: Path) -> list[str]:
    """Every non-empty line of ``page``'s ```text blocks (the output it shows)."""
    return [line for block in TEXT_BLOCK.findall(page.read_text()) for line in block.splitlines() if line.strip()]


def run_page(page: Path, workdir: Path, cwd: Path, timeout: int = 300) -> str:
    """Write ``page``'s scripts into ``workdir``, run them from ``cwd``; their stdout, joined."""
    out = []
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MPLBACKEND": "Agg"}
    for name, source in scripts(page).items():
        path = workdir / name
        path.write_text(source)
        result = subprocess.run(
            [sys.executable, str(path)], cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout
        )
        assert result.returncode == 0, f"{page.name}: {name} failed:\n{result.stdout[-2000:]}\n{result.stderr[-4000:]}"
        out.append(result.stdout)
    return "\n".join(out)


def test_use_the_learned_reward_runs(tmp_path):
    page = TUTORIALS / "learned-reward.md"
    assert list(scripts(page)) == ["tutorial.py", "parallel.py"]
    stdout = run_page(page, tmp_path, cwd=ROOT)  # the model's path is relative to the repository root
    lines = [line for line in shown_lines(page) if "tensor(" not in line]
    assert "parallel: torch.Size([2, 3, 1])" in lines, lines
    for line in lines:
        assert line in stdout, f"learned-reward.md shows {line!r}; the script printed:\n{stdout}"


def test_read_the_learning_curves_runs(tmp_path):
    page = TUTORIALS / "learning-curves.md"
    # From a scratch folder whose docs/ is the repository's: the committed runs are read, the plots land in it.
    (tmp_path / "docs").symlink_to(ROOT / "docs")
    work = tmp_path / "scripts"
    work.mkdir()
    stdout = run_page(page, work, cwd=tmp_path)
    assert (tmp_path / "reports" / "cpu_rep2" / "curves.png").is_file()
    lines = shown_lines(page)  # all of them: every number on the page comes from the committed eval.csv files
    assert len(lines) >= 20, lines
    for line in lines:
        assert line in stdout, f"learning-curves.md shows {line!r}; the script printed:\n{stdout}"
