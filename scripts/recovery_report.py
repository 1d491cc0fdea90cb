"""Print the recovery-accuracy table of docs/recovery.md (ANSUR II held-out 10 %).

Usage: .venv/bin/python scripts/recovery_report.py [--trials 100] [--seed 0] [--data-dir DIR]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from bodysize_build.recovery_eval import recovery_report  # noqa: E402


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=100, help="random subsets per count (default 100)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the subset draws (default 0)")
    parser.add_argument("--data-dir", type=Path, default=None, help="folder of the ANSUR II CSVs")
    args = parser.parse_args()
    print(recovery_report(args.data_dir, trials=args.trials, seed=args.seed))
    return 0


if __name__ == "__main__":
    sys.exit(main())
