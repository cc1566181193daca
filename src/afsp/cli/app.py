"""The typer application and the helpers every command shares: JSON output and one-line errors."""

from __future__ import annotations

import json
import logging
import math
import sys
from collections.abc import Callable
from functools import wraps
from pathlib import Path
from typing import Any, TypeVar

import typer
from rich.console import Console
from typer.core import TyperGroup

try:  # typer >= 0.20 carries its own copy of click; older releases use click itself
    from typer._click import exceptions as click_exceptions
except ImportError:  # pragma: no cover
    from click import exceptions as click_exceptions


class _OneLineErrors(TyperGroup):
    """The root command: usage errors (a bad --seed, a value out of range, a missing option) are one line
    naming the option, like the project's own errors, instead of click's usage block and rich's box."""

    def main(self, args=None, prog_name=None, complete_var=None, standalone_mode=True, **extra):  # type: ignore[override]
        if not standalone_mode:
            return super().main(args, prog_name, complete_var, standalone_mode, **extra)
        try:
            code = super().main(args, prog_name, complete_var, False, **extra)
        except getattr(click_exceptions, "NoArgsIsHelpError", ()) as exc:
            exc.show()  # `afsp bench` alone: its help, as before
            sys.exit(exc.exit_code)
        except click_exceptions.ClickException as exc:
            typer.echo(f"error: {usage_message(exc)}", err=True)
            sys.exit(exc.exit_code)
        except typer.Abort:
            typer.echo("Aborted!", err=True)
            sys.exit(1)
        # Without standalone mode a command's return value comes back here; only typer.Exit carries a code.
        sys.exit(code if isinstance(code, int) else 0)


# typer's pydantic-based conversion says "Input should be ..."; these say what was expected in the CLI's words.
_EXPECTED = {
    "int_parsing": "an integer", "int_from_float": "an integer", "float_parsing": "a number",
    "bool_parsing": "true or false", "finite_number": "a finite number",
}
_BOUND = {"greater_than_equal": ">=", "greater_than": ">", "less_than_equal": "<=", "less_than": "<"}


def usage_message(exc: Exception) -> str:
    """One line for a usage error: ``--seed: expected an integer, got 'abc' (see 'afsp run --help')``."""
    param = getattr(exc, "param", None)
    ctx = getattr(exc, "ctx", None)
    see = f" (see '{ctx.command_path} --help')" if ctx is not None else ""
    if param is None or isinstance(exc, click_exceptions.MissingParameter):
        return exc.format_message().rstrip(".") + see  # type: ignore[attr-defined]
    name = max(getattr(param, "opts", None) or [param.name or "value"], key=len)
    if not name.startswith("-"):
        name = name.upper()  # an argument, shown as in the usage line
    error = _first_pydantic_error(exc)
    if error is None:
        return f"{name}: {str(getattr(exc, 'message', exc)).rstrip('.')}{see}"
    kind, bound = error.get("type", ""), error.get("ctx") or {}
    op = _BOUND.get(kind)
    if op is not None:
        expected = f"a value {op} {next(iter(bound.values()), '?')}"
    else:
        expected = _EXPECTED.get(kind) or str(error.get("msg", "a valid value")).removeprefix("Input should be ")
    return f"{name}: expected {expected}, got {error.get('input')!r}{see}"


def _first_pydantic_error(exc: Exception) -> dict | None:
    errors = getattr(exc.__cause__, "errors", None)
    if not callable(errors):
        return None
    try:
        found = errors()
    except Exception:  # noqa: BLE001 - only a richer message is lost
        return None
    return found[0] if found else None


app = typer.Typer(
    name="afsp",
    cls=_OneLineErrors,
    help="Agentic Fast-Slow Planning: topology perception, LLM directives, Semantic-Guided A* and LTV-MPC.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    # Plain click help: typer's rich help prints a "<bool>" type after every flag.
    rich_markup_mode=None,
)


def _print_version(value: bool) -> None:
    if value:
        from afsp import __version__

        typer.echo(f"afsp {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: bool = typer.Option(False, "--version", is_eager=True, callback=_print_version,
                                 help="Print the version and exit."),
) -> None:
    """Options of ``afsp`` itself, given before the command (the app's help text is set above)."""


console = Console(stderr=True)
F = TypeVar("F", bound=Callable[..., Any])


class UsageError(ValueError):
    """Bad input from the user; printed as one line, exit code 2."""


def user_errors(func: F) -> F:
    """Turn the library's input errors into a one-line message and exit code 2, never a traceback."""
    from afsp.scenario import ScenarioError

    @wraps(func)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return func(*args, **kwargs)
        except (UsageError, ScenarioError, FileNotFoundError) as exc:
            typer.echo(f"error: {exc}", err=True)
            raise typer.Exit(2) from None
        except ValueError as exc:
            typer.echo(f"error: {exc}", err=True)
            raise typer.Exit(2) from None

    return wrapper  # type: ignore[return-value]


def print_json(data: Any) -> None:
    """Print strict JSON: a NaN or infinity (Python's json writes them bare, which no JSON parser reads) is null."""
    sys.stdout.write(json.dumps(_finite(data), indent=2, default=_json_default, allow_nan=False) + "\n")


def _finite(value: Any) -> Any:
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_finite(v) for v in value]
    if hasattr(value, "tolist") or hasattr(value, "model_dump"):
        return _finite(_json_default(value))
    return value


def _json_default(value: Any) -> Any:
    if hasattr(value, "tolist"):
        return value.tolist()
    if hasattr(value, "model_dump"):
        return value.model_dump(mode="json")
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")


def ensure_out_dir(out: Path, option: str = "--out") -> Path:
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:  # checked up front (afsp.cli.paths); this covers what changed since
        raise UsageError(f"{option}: cannot write {out}: {exc.strerror or exc}") from None
    return out


def configure_logging(verbose: bool) -> None:
    logging.basicConfig(level=logging.INFO if verbose else logging.WARNING,
                        format="%(levelname)s %(name)s: %(message)s")
