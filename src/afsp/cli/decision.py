"""``afsp decide`` (topology + DrivePlan of a scenario) and ``afsp exp1`` (decision consistency experiment)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import typer

from afsp.cli.app import UsageError, app, configure_logging, ensure_out_dir, print_json, user_errors
from afsp.cli.paths import check_out_dir, check_out_file

_BACKEND_HELP = "Decision maker: rules (offline default), openai (any OpenAI-compatible server) or replay."


def _llm_options(model: str | None, base_url: str | None, api_key_env: str, timeout: float, retries: int,
                 temperature: float, answer_format: str, cassette: Path | None, record: bool,
                 on_miss: str) -> dict[str, Any]:
    if answer_format not in ("text", "json"):
        raise UsageError(f"--answer-format: expected text or json, got {answer_format!r}")
    if on_miss not in ("error", "fallback"):
        raise UsageError(f"--on-miss: expected error or fallback, got {on_miss!r}")
    return {"model": model, "base_url": base_url, "api_key_env": api_key_env, "timeout_s": timeout,
            "max_retries": retries, "temperature": temperature, "answer_format": answer_format,
            "cassette": str(cassette) if cassette else None, "record": record, "on_miss": on_miss}


def _maker(name: str, llm: dict[str, Any]) -> Any:
    from afsp.decision import make_decision_maker

    if name == "rules":
        return make_decision_maker("rules")
    options = {k: v for k, v in llm.items() if v is not None}
    if name == "openai":
        options = {k: v for k, v in options.items() if k not in ("cassette", "record", "on_miss")}
    elif name == "replay" and not llm.get("cassette"):
        raise UsageError("--cassette: expected a cassette file for the replay backend")
    return make_decision_maker(name, **options)


def _check_prompt_version(version: str) -> str:
    from afsp.decision.prompts import AUTO_PROMPT_VERSION, PROMPT_VERSIONS

    choices = (AUTO_PROMPT_VERSION, *PROMPT_VERSIONS)
    if version not in choices:
        raise UsageError(f"--prompt-version: expected one of {', '.join(choices)}, got {version!r}")
    return version


def _check_backend(name: str, option: str) -> None:
    from afsp.decision import DECIDERS

    if name not in DECIDERS:
        raise UsageError(f"{option}: expected one of {', '.join(DECIDERS)}, got {name!r}")


# Options shared by both commands (typer needs them spelled out per command).
_MODEL = typer.Option(None, "--model", help="Model name (default deepseek-chat).")
_BASE_URL = typer.Option(None, "--base-url", help="OpenAI-compatible base URL (default $OPENAI_BASE_URL).")
_KEY_ENV = typer.Option("OPENAI_API_KEY", "--api-key-env", help="Environment variable holding the API key.")
_TIMEOUT = typer.Option(30.0, "--timeout", help="Per-request timeout [s].")
_RETRIES = typer.Option(2, "--retries", help="Retries after a timeout, 429 or 5xx.")
_TEMPERATURE = typer.Option(0.0, "--temperature", help="Sampling temperature of the LLM.")
_FORMAT = typer.Option("text", "--answer-format", help="Ask for the paper's text schema or JSON (JSON mode).")
_CASSETTE = typer.Option(None, "--cassette", help="Replay cassette (JSON lines) for --backend replay.")
_RECORD = typer.Option(False, "--record", help="With replay: ask the openai backend and record its answers.")
_ON_MISS = typer.Option("error", "--on-miss", help="Replay miss: error (exit 2) or fallback (to rules).")


@app.command("decide")
@user_errors
def decide(
    scenario: str = typer.Option(..., "--scenario", "-s", help="Built-in scenario name or a YAML file."),
    backend: str = typer.Option("rules", "--backend", "--decider", help=_BACKEND_HELP),
    model: str | None = _MODEL,
    base_url: str | None = _BASE_URL,
    api_key_env: str = _KEY_ENV,
    timeout: float = _TIMEOUT,
    retries: int = _RETRIES,
    temperature: float = _TEMPERATURE,
    answer_format: str = _FORMAT,
    cassette: Path | None = _CASSETTE,
    record: bool = _RECORD,
    on_miss: str = _ON_MISS,
    prompt_version: str = typer.Option("auto", "--prompt-version",
                                       help="LLM prompt: auto (v1 = the paper's for static scenes, v3 when an "
                                            "object moves: v2's speeds and gaps plus the faster-lane "
                                            "incentive), v1, v2 or v3."),
    noise: bool = typer.Option(True, "--noise/--no-noise", help="Oracle detector noise (paper Table I)."),
    seed: int = typer.Option(0, "--seed", min=0, help="Seed of the detector noise and of the vehicles a "
                             "scenario's traffic: block spawns (docs/traffic.md)."),
    ego_x: float | None = typer.Option(None, "--ego-x", help="Decide from a later ego position x [m]."),
    ego_lane: int | None = typer.Option(None, "--ego-lane", help="Decide with the ego in this lane."),
    json_out: bool = typer.Option(False, "--json", help="Print machine-readable JSON."),
    out: Path | None = typer.Option(None, "--out", help="Write topology, prompt, decision and frame here."),
    verbose: bool = typer.Option(False, "--verbose", "-v", help="Log progress."),
) -> None:
    """Perceive a scenario's scene as a topology graph and decide a DrivePlan for it."""
    from afsp.decision import DecisionRequest, PromptBuilder
    from afsp.perception import NoiseModel, OracleDetector, ego_from_scenario, objects_from_scenario
    from afsp.scenario import load_scenario
    from afsp.scenario.traffic import spawn_traffic

    configure_logging(verbose)
    _check_backend(backend, "--backend")
    _check_outputs(out, cassette, record)
    llm = _llm_options(model, base_url, api_key_env, timeout, retries, temperature, answer_format, cassette,
                       record, on_miss)
    llm["prompt_version"] = _check_prompt_version(prompt_version)
    loaded = spawn_traffic(load_scenario(scenario), seed)
    if ego_lane is not None and not 0 <= ego_lane < loaded.road.lanes:
        raise UsageError(f"--ego-lane: expected a lane index 0..{loaded.road.lanes - 1}, got {ego_lane}")
    if ego_x is not None and not loaded.ego.x <= ego_x < loaded.goal.x:
        raise UsageError(f"--ego-x: expected a position from {loaded.ego.x:g} to before the goal at "
                         f"{loaded.goal.x:g} m, got {ego_x:g}")
    detector = OracleDetector(noise=NoiseModel() if noise else NoiseModel.none(), seed=seed)
    objects, ego = objects_from_scenario(loaded), ego_from_scenario(loaded, ego_x, ego_lane)
    request = DecisionRequest.from_state(loaded, objects, ego, detector)
    maker = _maker(backend, llm)
    result = maker.decide(request)
    plan = result.plan
    record_out = {
        "scenario": loaded.name, "backend": backend, "topology_text": request.topology_text,
        "topology": request.topology.model_dump(mode="json"), "text_bytes": request.topology.text_bytes,
        "json_bytes": request.topology.json_bytes, "directives": [d.value for d in plan.directives],
        "style": plan.style.value, "reference_speed": plan.reference_speed, "reasoning": plan.reasoning,
        "source": result.source, "fallback_used": result.fallback_used, "latency_s": result.latency_s,
        "verification": result.verification.status.value, "decision": result.model_dump(mode="json"),
    }
    if out is not None:
        from afsp.perception.render import jpeg_bytes, render_frame

        folder = ensure_out_dir(out)
        (folder / "topology.txt").write_text(request.topology_text + "\n", encoding="utf-8")
        (folder / "topology.json").write_text(request.topology.to_json() + "\n", encoding="utf-8")
        (folder / "decision.json").write_text(json.dumps(record_out, indent=2) + "\n", encoding="utf-8")
        prompt = PromptBuilder(prompt_version, answer_format).build(request)  # type: ignore[arg-type]
        (folder / "prompt.json").write_text(json.dumps({"version": prompt.version, "messages": prompt.as_list()},
                                                       indent=2, ensure_ascii=False) + "\n", encoding="utf-8")
        (folder / "frame.jpg").write_bytes(jpeg_bytes(render_frame(objects, ego, loaded.road, detector.camera)))
    if json_out:
        print_json(record_out)
        return
    typer.echo(f"# topology of {loaded.name} ({len(request.topology.nodes)} objects, "
               f"{request.topology.text_bytes} bytes)")
    typer.echo(request.topology_text or "(no objects detected)")
    typer.echo("")
    typer.echo(f"Drive Plan: [{', '.join(plan.tokens())}]")
    typer.echo(f"Drive Style: {plan.style.value.capitalize()} ({plan.reference_speed:.2f} m/s)")
    typer.echo(f"Reasoning: {plan.reasoning}")
    extra = f", fallback: {result.fallback_reason}" if result.fallback_used else ""
    typer.echo(f"# backend {result.backend}, source {result.source}, latency {result.latency_s * 1e3:.1f} ms, "
               f"verification {result.verification.status.value}{extra}")


def _check_outputs(out: Path | None, cassette: Path | None, record: bool) -> None:
    check_out_dir(out)
    if record:  # --record appends the answers to the cassette
        check_out_file(cassette, "--cassette")


def _parse_samples(text: str) -> tuple[int, int]:
    parts = text.split(",")
    try:
        values = tuple(int(p) for p in parts)
    except ValueError:
        values = ()
    if len(values) != 2 or min(values) < 1:
        raise UsageError(f"--samples: expected two positive integers M,N, got {text!r}")
    return values  # type: ignore[return-value]


@app.command("exp1")
@user_errors
def exp1(
    a: str = typer.Option("rules", "--a", help="Decision maker A (rules, openai or replay)."),
    b: str = typer.Option("rules", "--b", help="Decision maker B (rules, openai or replay)."),
    samples: str = typer.Option("5,5", "--samples", help="M,N: samples of A and of B per scene."),
    scenes: int = typer.Option(20, "--scenes", help="Decision-worthy random scenes besides the built-ins."),
    seed: int = typer.Option(0, "--seed", min=0, help="First random-scenario seed."),
    noise: bool = typer.Option(True, "--noise/--no-noise", help="Oracle detector noise (paper Table I)."),
    model: str | None = _MODEL,
    base_url: str | None = _BASE_URL,
    api_key_env: str = _KEY_ENV,
    timeout: float = _TIMEOUT,
    retries: int = _RETRIES,
    temperature: float = typer.Option(0.7, "--temperature", help="Sampling temperature of an LLM side."),
    answer_format: str = _FORMAT,
    cassette: Path | None = _CASSETTE,
    record: bool = _RECORD,
    on_miss: str = _ON_MISS,
    json_out: bool = typer.Option(False, "--json", help="Print the summary as JSON."),
    out: Path | None = typer.Option(None, "--out", help="Write exp1.json, CSV, histograms and a frame here."),
    verbose: bool = typer.Option(False, "--verbose", "-v", help="Log progress."),
) -> None:
    """Experiment 1 (decision part): consistency of A vs B, latencies, topology bytes vs JPEG bytes."""
    from afsp.experiments.exp1 import Exp1Config, collect_scenes, run_exp1, write_outputs

    configure_logging(verbose)
    _check_backend(a, "--a")
    _check_backend(b, "--b")
    _check_outputs(out, cassette, record)
    if a == "replay" and b == "replay":
        raise UsageError("--a/--b: only one side can replay the cassette; use rules or openai for the other")
    config = Exp1Config(a=a, b=b, samples=_parse_samples(samples), scenes=scenes, seed=seed, noise=noise)
    llm = _llm_options(model, base_url, api_key_env, timeout, retries, temperature, answer_format, cassette,
                       record, on_miss)
    maker_a, maker_b = _maker(a, llm), _maker(b, llm)
    chosen = collect_scenes(config)
    record_out = run_exp1(config, maker_a, maker_b, chosen)
    files = write_outputs(record_out, out, chosen) if out is not None else []
    summary = record_out["summary"]
    if json_out:
        print_json({**summary, "files": [str(f) for f in files]})
        return
    score, lat_a, lat_b = summary["score"], summary["latency_a_s"], summary["latency_b_s"]
    randoms = sum(row["name"].startswith("random-") for row in record_out["scenes"])
    # Built-in scenarios that share a world (paper-s1/s2/s3) count once, so K random scenes give K + 3.
    typer.echo(f"scenes: {summary['scenes']} ({summary['scenes'] - randoms} built-in worlds + {randoms} random)  "
               f"A={summary['a']}  B={summary['b']}  samples {samples}")
    if summary["scenes"]:
        typer.echo(f"consistency score: mean {score['mean']:.3f}, median {score['median']:.3f}")
        typer.echo(f"latency A: median {lat_a['median'] * 1e3:.2f} ms, p90 {lat_a['p90'] * 1e3:.2f} ms; "
                   f"latency B: median {lat_b['median'] * 1e3:.2f} ms, p90 {lat_b['p90'] * 1e3:.2f} ms")
        typer.echo(f"bytes: topology text {summary['text_bytes_mean']:.0f}, JSON {summary['json_bytes_mean']:.0f}, "
                   f"JPEG {summary['jpeg_bytes_mean']:.0f} (x{summary['jpeg_to_text_ratio']:.1f})")
        typer.echo(f"B: fallbacks {summary['fallbacks_b']}, invalid answers {summary['invalid_answers_b']}, "
                   f"backend errors {summary['backend_errors_b']}")
    for path in files:
        typer.echo(f"wrote {path}")
