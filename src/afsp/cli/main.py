"""Entry point of the ``afsp`` command: importing the command modules registers their commands."""

from __future__ import annotations

from afsp.cli import bench, decision, exp2, exp3, plan, refine, run, scenarios  # noqa: F401  (registers commands)
from afsp.cli.app import app


def main() -> None:
    app()


if __name__ == "__main__":
    main()
