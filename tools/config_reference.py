"""Write the SAC recipe's config reference, docs/reference/config.md and config-groups.md, from the code.

    python tools/config_reference.py           # write it
    python tools/config_reference.py --check   # exit 1 if the committed page is out of date

``tests/rl/test_config_reference.py`` fails when the committed page differs from what this writes.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from tvr_rl.rl.config_reference import reference_pages

ROOT = Path(__file__).resolve().parents[1]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="compare, do not write")
    args = parser.parse_args(argv)
    stale = []
    for rel, text in reference_pages(ROOT / "recipes" / "sac").items():
        page = ROOT / rel
        if args.check:
            if not page.is_file() or page.read_text() != text:
                stale.append(rel)
            continue
        page.parent.mkdir(parents=True, exist_ok=True)
        page.write_text(text)
        print(rel)
    if stale:
        print(f"{', '.join(stale)} out of date: run python tools/config_reference.py", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
