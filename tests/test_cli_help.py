"""Every `afsp` command and subcommand has --help, and every leaf command offers --json."""

import typer
from typer.testing import CliRunner

from afsp.cli.main import app

# `afsp serve` runs a server until stopped; it has nothing to print as a result (its --openapi prints JSON).
NO_JSON = {("serve",)}


def leaves(command, path: tuple[str, ...] = ()):
    if hasattr(command, "commands"):
        for name, sub in command.commands.items():
            yield from leaves(sub, (*path, name))
    else:
        yield path, command


def test_every_command_has_help_and_json():
    root = typer.main.get_command(app)
    found = list(leaves(root))
    assert len(found) >= 20
    runner = CliRunner()
    for path, command in found:
        result = runner.invoke(app, [*path, "--help"], terminal_width=200)
        assert result.exit_code == 0, (path, result.output)
        assert "Usage" in result.output, path
        options = {opt for param in command.params for opt in getattr(param, "opts", [])}
        if path not in NO_JSON:
            assert "--json" in options, f"afsp {' '.join(path)} has no --json"
