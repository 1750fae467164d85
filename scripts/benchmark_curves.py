"""Learning curves of benchmark runs, finished or not, as a Markdown table.

``kambara benchmark`` plots the curves of complete runs; a run stopped at a deadline
still has its EvalCallback evaluations (``runs/<task>__<method>__<seed>/eval/
evaluations.npz``, one episode per point). This prints, for each evaluation step that
every listed run of a method has reached, the mean return over the runs and each run's
return, for the run folders of one or more benchmark folders (``<out>`` or
``<out>.partial-<pid>``), so that methods can be compared at equal env steps::

    python scripts/benchmark_curves.py /tmp/mem3/curve300k /tmp/mem3/lstm300k.partial-1 \
        --task DepthHeading --every 50000
"""

from __future__ import annotations

import argparse
import sys
from collections import defaultdict
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from agents.benchmark import _curve  # noqa: E402


def curves(folders, task: str) -> dict[str, dict[int, list[float]]]:
    """{method: {env steps: [return of each run evaluated there]}}."""
    out: dict[str, dict[int, list[float]]] = defaultdict(lambda: defaultdict(list))
    for folder in folders:
        runs = Path(folder) / "runs"
        if not runs.is_dir():
            raise ValueError(f"{folder}: no runs/ folder; expected a benchmark folder")
        for run in sorted(runs.glob(f"{task}__*__*")):
            method = run.name.split("__")[1]
            for step, ret in zip(*_curve(run)):
                out[method][step].append(ret)
    return out


def table(data, every: int) -> str:
    lines = ["| method | env steps | runs | mean return | each run |", "|---|---|---|---|---|"]
    for method, by_step in data.items():
        n = max(len(v) for v in by_step.values())
        for step in sorted(by_step):
            rets = by_step[step]
            if len(rets) < n or step % every:
                continue
            each = ", ".join(f"{r:.0f}" for r in rets)
            lines.append(f"| {method} | {step} | {n} | {sum(rets) / n:.1f} | {each} |")
    return "\n".join(lines)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("folders", nargs="+")
    p.add_argument("--task", default="DepthHeading")
    p.add_argument("--every", type=int, default=1, help="only steps divisible by this")
    args = p.parse_args()
    print(table(curves(args.folders, args.task), args.every))


if __name__ == "__main__":
    main()
