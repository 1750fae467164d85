"""Command line: ``python -m kambara_env.thesis {simulate,filter} [options]``."""

from __future__ import annotations

import sys

USAGE = """usage: python -m kambara_env.thesis {simulate,filter} [--help] [options]

  simulate   the thesis' input profile through the linear and the ground-frame model
  filter     the thesis' simulation data through its Kalman filter (Figures 21-23)
"""


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help"):
        print(USAGE)
        return 0 if argv else 2
    command, rest = argv[0], argv[1:]
    if command == "simulate":
        from kambara_env.thesis.simulate import main as run
    elif command == "filter":
        from kambara_env.thesis.filter import main as run
    else:
        print(f"unknown command {command!r}; expected 'simulate' or 'filter'\n\n{USAGE}",
              file=sys.stderr)
        return 2
    return run(rest)


if __name__ == "__main__":
    raise SystemExit(main())
