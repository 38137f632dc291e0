"""docs/rewards.md's python blocks run as written, from the repository root (the committed models)."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]

pytestmark = pytest.mark.slow


def test_the_python_blocks_of_rewards_md_run(tmp_path):
    blocks = re.findall(r"```python\n(.*?)```", (ROOT / "docs" / "rewards.md").read_text(), flags=re.S)
    assert len(blocks) == 3, "docs/rewards.md: the example, the batched reward, the door's views"
    # one script, as a reader would paste the page: the batched block inside the example's __main__ guard
    first, batched, door = blocks
    inside = "".join(f"    {line}\n" for line in batched.splitlines())
    check = "\nassert make_reward_transform(door, task='door').shaping.in_key == 'progress'\n"
    script = tmp_path / "rewards_md.py"
    script.write_text(first + inside + "    print(sorted(batch['next'].keys()))\n" + door + check)
    result = subprocess.run([sys.executable, str(script)], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr[-3000:]
    assert "torch.Size([2, 3, 1])" in result.stdout and "'env_reward'" in result.stdout
