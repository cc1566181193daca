"""Entry point of the ``afsp`` command: importing the command modules registers their commands."""

from __future__ import annotations

from afsp.cli import (  # noqa: F401  (imported for the commands they register)
    bench,
    decision,
    exp2,
    exp3,
    plan,
    refine,
    run,
    scenarios,
    serve,
    suite,
    traffic,
    vlm,
)
from afsp.cli.app import app


def main() -> None:
    app()


if __name__ == "__main__":
    main()
