"""``afsp serve``: the cloud side as an HTTP service; ``afsp bench serve``: its load test."""

from __future__ import annotations

import json
from pathlib import Path

import typer

from afsp.cli.app import UsageError, app, configure_logging, print_json, user_errors
from afsp.cli.bench import bench_app
from afsp.cli.options import decider_options
from afsp.cli.paths import check_memory_file
from afsp.service.config import (
    DEFAULT_BODY_TIMEOUT_S,
    DEFAULT_COMPUTE_BUDGET_S,
    DEFAULT_COMPUTE_WORKERS,
    DEFAULT_MAX_CONCURRENCY,
    DEFAULT_MAX_PER_CLIENT,
)


@app.command()
@user_errors
def serve(
    host: str = typer.Option("127.0.0.1", "--host", help="Address to listen on. Any host other than loopback "
                             "needs a bearer token."),
    port: int = typer.Option(8765, "--port", help="TCP port (0: a free one)."),
    memory: Path | None = typer.Option(None, "--memory", help="Shared refinement memory (SQLite; default "
                                       "$AFSP_MEMORY, else ~/.cache/afsp/memory.sqlite)."),
    no_memory: bool = typer.Option(False, "--no-memory", help="Refine without a memory (nothing is saved)."),
    decider: str = typer.Option("rules", "--decider", help="rules (offline, default), openai or replay."),
    base_url: str | None = typer.Option(None, "--base-url", help="openai/replay: OpenAI-compatible endpoint "
                                        "(default $OPENAI_BASE_URL)."),
    model: str | None = typer.Option(None, "--model", help="openai/replay: model name."),
    cassette: str | None = typer.Option(None, "--cassette", help="replay: recorded answers (JSON lines)."),
    refiner: str = typer.Option("rules", "--refiner", help="rules (offline, default) or llm."),
    token_file: Path | None = typer.Option(None, "--token-file", help="File whose first line is the bearer "
                                           "token (default: $AFSP_SERVICE_TOKEN; none: no authentication)."),
    max_body: int = typer.Option(256 * 1024, "--max-body", help="Largest request body [bytes]."),
    max_concurrency: int = typer.Option(DEFAULT_MAX_CONCURRENCY, "--max-concurrency", help="Requests served "
                                        "at once (counted once their body is in); more are answered 503."),
    max_per_client: int = typer.Option(DEFAULT_MAX_PER_CLIENT, "--max-per-client", help="Requests one client "
                                       "address may have open (sending or in flight); more are answered 429."),
    body_timeout: float = typer.Option(DEFAULT_BODY_TIMEOUT_S, "--body-timeout", help="Seconds a client has to "
                                       "send its whole body; later: 408."),
    compute_workers: int = typer.Option(DEFAULT_COMPUTE_WORKERS, "--compute-workers", help="Threads that run "
                                        "decisions, plans and refinements."),
    compute_budget: float = typer.Option(DEFAULT_COMPUTE_BUDGET_S, "--compute-budget", help="Seconds one "
                                         "request may take, waiting for a worker included; later: 503."),
    access_log: bool = typer.Option(False, "--access-log", help="Log every request line (never the token)."),
    openapi: bool = typer.Option(False, "--openapi", help="Print the OpenAPI schema as JSON and exit."),
    verbose: bool = typer.Option(False, "--verbose", "-v", help="Log at INFO level."),
) -> None:
    """Serve decision, planning, refinement and the shared memory over HTTP (versioned endpoints under /v1)."""
    _require_serve_extra()
    from afsp.service import ServiceConfig, openapi_schema, read_token
    from afsp.service import serve as run_service

    if openapi:
        print_json(openapi_schema())
        return
    configure_logging(verbose)
    options = decider_options(decider, base_url, model, cassette, choices=("rules", "openai", "replay"))
    if decider != "rules":
        # A model's waits end with the request's budget, so a slow model cannot hold a worker past it.
        options.setdefault("budget_s", compute_budget)
    store = None
    if not no_memory:
        from afsp.planning.refinement import Memory, default_memory_path

        # Refuses a foreign or corrupt file, or a folder it cannot write in, now rather than at the first request.
        store = Memory.open(check_memory_file(memory or default_memory_path())).path
    config = ServiceConfig(host=host, port=port, token=read_token(token_file), memory=store, decider=decider,
                           decider_options=options, refiner=refiner, max_body_bytes=max_body,
                           max_concurrency=max_concurrency, max_per_client=max_per_client,
                           body_timeout_s=body_timeout, compute_workers=compute_workers,
                           compute_budget_s=compute_budget, access_log=access_log).check()
    run_service(config)


@bench_app.command("serve")
@user_errors
def bench_serve_command(
    url: str | None = typer.Option(None, "--url", help="A running service on loopback (default: start one on "
                                   "127.0.0.1 in a child process for the run)."),
    clients: int = typer.Option(50, "--clients", help="Concurrent simulated vehicles."),
    requests: int = typer.Option(20, "--requests", help="Requests per vehicle."),
    rate: float = typer.Option(0.0, "--rate", help="Requests per second per vehicle (0: back to back)."),
    timeout: float = typer.Option(10.0, "--timeout", help="Per-request limit [s]; later answers count as lost."),
    token_file: Path | None = typer.Option(None, "--token-file", help="Bearer token file (default "
                                           "$AFSP_SERVICE_TOKEN)."),
    json_out: bool = typer.Option(False, "--json", help="Print machine-readable JSON."),
) -> None:
    """Load test: N vehicles ask /v1/decide (offline decider) M times each; p50/p99, throughput, lost, errors."""
    import tempfile

    _require_serve_extra()
    from afsp.service import ServiceProcess, read_token
    from afsp.service.loadtest import run_load

    token = read_token(token_file)
    if url is not None:
        result = run_load(url, clients, requests, token=token, rate_hz=rate, timeout_s=timeout)
        result["server"] = "external"
    else:
        with tempfile.TemporaryDirectory(prefix="afsp-bench-") as tmp, \
                ServiceProcess(memory=Path(tmp) / "memory.sqlite", max_concurrency=max(64, clients),
                               max_per_client=max(DEFAULT_MAX_PER_CLIENT, clients)) as service:
            result = run_load(service.url, clients, requests, rate_hz=rate, timeout_s=timeout)
        result["server"] = "child process (afsp serve on 127.0.0.1, rules decider)"
    if json_out:
        print_json(result)
        return
    typer.echo(json.dumps(result, indent=2))


def _require_serve_extra() -> None:
    """A one-line answer instead of an ImportError when the service's packages are missing."""
    import importlib.util

    missing = [name for name in ("fastapi", "uvicorn") if importlib.util.find_spec(name) is None]
    if missing:
        raise UsageError(f"the service needs {' and '.join(missing)}: pip install 'afsp[serve]'")
