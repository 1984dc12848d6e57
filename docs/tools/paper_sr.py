"""The paper's own arithmetic (docs/results.md section 5.1), printed: both tables, from the paper's
three printed sr values and docs/results/main/study.json. The computation is
services/experiments/study/arithmetic.py; ``cpt study --render-only`` puts the same tables into
docs/results.md.

    python docs/tools/paper_sr.py
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from services.experiments.study.arithmetic import tables  # noqa: E402

MAIN = ROOT / "docs" / "results" / "main"


def main() -> None:
    runs = int(json.loads((MAIN / "summary.json").read_text())["config"]["runs"])
    counts, gate = tables(json.loads((MAIN / "study.json").read_text()), runs)
    print("\n".join([*counts, "", *gate]))


if __name__ == "__main__":
    main()
