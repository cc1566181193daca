"""The ``afsp`` command-line interface (typer). Commands parse options, call library functions and print."""
