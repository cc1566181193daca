"""``afsp render``, ``afsp dataset build`` and ``afsp vlm tiny|train|eval|detect|compare``: the VLM topology
detector pipeline (renderer, dataset, two-stage fine-tuning, evaluation, inference)."""

from __future__ import annotations

import json
import logging
import os
from pathlib import Path

import typer

from afsp.cli.app import app, configure_logging, print_json, user_errors
from afsp.cli.paths import check_out_dir, check_out_file

dataset_app = typer.Typer(help="Build datasets of rendered front-camera frames and their topology.",
                          no_args_is_help=True)
vlm_app = typer.Typer(help="Fine-tune, evaluate and run the VLM topology detector.", no_args_is_help=True)
app.add_typer(dataset_app, name="dataset")
app.add_typer(vlm_app, name="vlm")

log = logging.getLogger(__name__)

_RENDERER_HELP = "auto (panda3d if it starts, else the flat schematic frame), panda3d or schematic."


def _quiet_transformers() -> None:
    """No hub traffic unless asked, no progress bars from transformers on the command line."""
    os.environ.setdefault("HF_HUB_DISABLE_PROGRESS_BARS", "1")
    try:
        from transformers.utils import logging as hf_logging

        hf_logging.disable_progress_bar()
        hf_logging.set_verbosity_error()
    except ImportError:
        pass


def _library_errors():  # noqa: ANN202 - a tuple of exception types
    from afsp.perception.vlm.dataset import DatasetError
    from afsp.perception.vlm.model_io import CheckpointError
    from afsp.perception.vlm.renderer import RendererUnavailable

    return DatasetError, CheckpointError, RendererUnavailable


def _one_line(exc: Exception) -> None:
    typer.echo(f"error: {str(exc).splitlines()[0] if str(exc) else type(exc).__name__}", err=True)
    raise typer.Exit(2) from None


@app.command()
@user_errors
def render(
    scenario: str = typer.Option("paper-s1", "--scenario", "-s", help="Built-in scenario name or YAML file."),
    x: float | None = typer.Option(None, "--x", help="Ego position along the road [m] (default: the start)."),
    lane: int | None = typer.Option(None, "--lane", help="Ego lane (default: the scenario's start lane)."),
    out: Path = typer.Option(..., "--out", "-o", help="Image file to write (PNG or JPEG by extension)."),
    renderer: str = typer.Option("auto", "--renderer", help=_RENDERER_HELP),
    width: int = typer.Option(800, "--width", min=16, help="Image width [px]."),
    height: int = typer.Option(600, "--height", min=16, help="Image height [px]."),
    boxes: bool = typer.Option(False, "--boxes", help="Draw the ground-truth boxes on the frame."),
    json_out: bool = typer.Option(False, "--json", help="Print the frame's ground-truth topology as JSON."),
) -> None:
    """Render the ego's front-camera frame of a scenario (with the oracle's camera model)."""
    from afsp.perception.camera import Camera
    from afsp.perception.detector import NoiseModel, OracleDetector, ego_from_scenario, objects_from_scenario
    from afsp.perception.render import camera_inside
    from afsp.perception.vlm.renderer import make_renderer
    from afsp.scenario import load_scenario

    check_out_file(out, "--out", (".png", ".jpg", ".jpeg"))
    loaded = load_scenario(scenario)
    camera = Camera(width=width, height=height)
    ego = ego_from_scenario(loaded, x=x, lane=lane)
    objects = objects_from_scenario(loaded)
    try:
        drawer = make_renderer(renderer, camera)
    except _library_errors() as exc:
        _one_line(exc)
    inside = camera_inside(objects, ego, camera)
    if inside is not None:
        rear = inside.x - 0.5 * inside.length
        typer.echo(f"warning: the camera at x = {ego.x:g} m is inside {inside.category} #{inside.object_id} (x "
                   f"{rear:g} to {inside.x + 0.5 * inside.length:g} m), so the frame shows it from the inside; "
                   f"try --x {rear - 0.5 * loaded.ego.length - 1.0:g}", err=True)
    try:
        image = drawer.render(objects, ego, loaded.road)
    finally:
        drawer.close()
    graph = OracleDetector(camera, NoiseModel.none()).detect(objects, ego)
    if boxes:
        from PIL import ImageDraw

        draw = ImageDraw.Draw(image)
        for node in graph.nodes:
            x1, y1, x2, y2 = node.box
            draw.rectangle((x1 * width / 1000, y1 * height / 1000, x2 * width / 1000, y2 * height / 1000),
                           outline=(255, 0, 255))
    out.parent.mkdir(parents=True, exist_ok=True)
    image.save(out)
    if json_out:
        print_json({"out": str(out), "renderer": getattr(drawer, "display", None), "ego": [ego.x, ego.y, ego.psi],
                    "camera_inside": None if inside is None else inside.object_id,
                    "topology": graph.model_dump(mode="json"), "text": graph.to_text()})
        return
    typer.echo(f"wrote {out} ({width}x{height}, {getattr(drawer, 'display', '?')}, {len(graph.nodes)} visible)")


@dataset_app.command("build")
@user_errors
def dataset_build(
    frames: int = typer.Option(..., "--frames", "-n", min=1, help="Number of informative frames."),
    out: Path = typer.Option(..., "--out", "-o", help="Dataset directory (resumes a partial build there)."),
    seed: int = typer.Option(0, "--seed", min=0, help="Seed of scenes, poses and the split."),
    test_fraction: float = typer.Option(0.1, "--test-fraction", help="Share of frames in the test split."),
    renderer: str = typer.Option("auto", "--renderer", help=_RENDERER_HELP),
    width: int = typer.Option(800, "--width", min=16, help="Image width [px]."),
    height: int = typer.Option(600, "--height", min=16, help="Image height [px]."),
    json_out: bool = typer.Option(False, "--json", help="Print the manifest as JSON."),
    verbose: bool = typer.Option(False, "--verbose", "-v", help="Log progress details."),
) -> None:
    """Build a dataset: rendered frames, chat conversations (JSON lines) and a train/test split."""
    check_out_dir(out)
    from afsp.cli.progress import progress
    from afsp.perception.vlm.dataset import DatasetOptions, build_dataset

    configure_logging(verbose)
    options = DatasetOptions(frames=frames, seed=seed, test_fraction=test_fraction, width=width, height=height,
                             renderer=renderer)
    try:
        with progress("dataset build", frames, "frames", transient=True) as tick:
            manifest = build_dataset(out, options, progress=tick)
    except _library_errors() as exc:
        _one_line(exc)
    if json_out:
        print_json(manifest)
        return
    counts = manifest["counts"]
    typer.echo(f"wrote {out}: {counts['frames']} frames ({counts['train']} train, {counts['test']} test), "
               f"{counts['objects']} objects, renderer {manifest['renderer']}")


@vlm_app.command("tiny")
@user_errors
def vlm_tiny(
    out: Path = typer.Option(..., "--out", "-o", help="Directory to write the checkpoint to."),
    family: str = typer.Option("qwen2_vl", "--family", help="qwen2_vl, qwen2_5_vl or internvl."),
    seed: int = typer.Option(0, "--seed", min=0, help="Seed of the random weights."),
    json_out: bool = typer.Option(False, "--json", help="Print where the checkpoint went as JSON."),
) -> None:
    """Write a tiny random checkpoint (a few hundred thousand parameters) for smoke tests of the pipeline."""
    check_out_dir(out)
    _quiet_transformers()
    from afsp.perception.vlm.tiny import build_tiny_checkpoint

    try:
        path = build_tiny_checkpoint(out, family=family, seed=seed)
    except _library_errors() as exc:
        _one_line(exc)
    if json_out:
        print_json({"checkpoint": str(path), "family": family, "seed": seed, "weights": "random"})
        return
    typer.echo(f"wrote {path} ({family}, random weights)")


PRECISION_OPTION = typer.Option("auto", "--precision", help="auto (bf16-mixed on a GPU with bf16, fp32 on the "
                                "CPU), bf16-mixed (fp32 weights, bf16 autocast), bf16 (bf16 weights) or fp32.")


@vlm_app.command("train")
@user_errors
def vlm_train(
    model: str = typer.Option(..., "--model", help="Checkpoint directory (or a hub id with --allow-download)."),
    data: Path = typer.Option(..., "--data", help="Dataset directory (afsp dataset build)."),
    stage: str = typer.Option("both", "--stage", help="1 (vision + projector), 2 (all) or both (1 then 2)."),
    out: Path = typer.Option(Path("runs/vlm"), "--out", "-o", help="Directory for checkpoints and logs."),
    epochs: int = typer.Option(12, "--epochs", min=1, help="Epochs per stage (paper: 12)."),
    lr: float = typer.Option(8e-5, "--lr", help="Peak learning rate (paper: 8e-5)."),
    batch_size: int = typer.Option(4, "--batch-size", min=1, help="Frames per device per step."),
    grad_accum: int = typer.Option(1, "--grad-accum", min=1, help="Gradient accumulation steps."),
    max_steps: int | None = typer.Option(None, "--max-steps", help="Optimizer steps per stage at most."),
    select: str = typer.Option("loss", "--select", help="Best checkpoint by validation loss or iou."),
    lora: bool = typer.Option(False, "--lora", help="Stage 2 with LoRA adapters on the language model (peft)."),
    seed: int = typer.Option(0, "--seed", min=0, help="Seed of shuffling and the validation split."),
    precision: str = PRECISION_OPTION,
    device: str | None = typer.Option(None, "--device", help="cpu, cuda or cuda:N (default: this rank's GPU if "
                                      "there is one, else the CPU)."),
    trust_remote_code: bool = typer.Option(False, "--trust-remote-code", help="Allow a checkpoint's own code."),
    allow_download: bool = typer.Option(False, "--allow-download", help="Allow fetching --model from a hub."),
    json_out: bool = typer.Option(False, "--json", help="Print the training summary as JSON."),
    verbose: bool = typer.Option(False, "--verbose", "-v", help="Log every epoch."),
) -> None:
    """Fine-tune a VLM on a dataset: stage 1 (language frozen), stage 2 (everything) or both."""
    check_out_dir(out)
    configure_logging(verbose)
    _quiet_transformers()
    from afsp.perception.vlm.train import TrainConfig, train

    config = TrainConfig(stage=stage, epochs=epochs, learning_rate=lr, batch_size=batch_size,
                         grad_accum=grad_accum, max_steps=max_steps, select=select, lora=lora, seed=seed,
                         precision=precision, device=device)
    try:
        result = train(model, data, out, config, trust_remote_code=trust_remote_code,
                       allow_download=allow_download,
                       progress=None if json_out else lambda row: typer.echo(
                           f"stage {row['stage']} epoch {row['epoch']}: train loss {row['train_loss']:.4f}, "
                           f"val loss {row['val_loss']:.4f}", err=True))
    except _library_errors() as exc:
        _one_line(exc)
    if result.rank != 0:
        return
    if json_out:
        print_json(result.to_dict())
        return
    typer.echo(f"best checkpoint: {result.best} ({result.precision}, {result.world_size} process"
               f"{'es' if result.world_size > 1 else ''})")


@vlm_app.command("eval")
@user_errors
def vlm_eval(
    model: str | None = typer.Option(None, "--model", help="Checkpoint to evaluate (omit: oracle row only)."),
    data: Path = typer.Option(..., "--data", help="Dataset directory."),
    split: str = typer.Option("test", "--split", help="train, test or all."),
    limit: int | None = typer.Option(None, "--limit", min=1, help="Evaluate the first N frames only."),
    batch_size: int = typer.Option(4, "--batch-size", min=1, help="Frames per generate call."),
    max_new_tokens: int = typer.Option(512, "--max-new-tokens", min=1, help="Generation budget per frame."),
    distance_threshold: float = typer.Option(1.0, "--distance-threshold", help="Distance error [m] that counts "
                                             "as a distance error."),
    oracle: bool = typer.Option(True, "--oracle/--no-oracle", help="Add the oracle detector's reference row."),
    trust_remote_code: bool = typer.Option(False, "--trust-remote-code", help="Allow a checkpoint's own code."),
    allow_download: bool = typer.Option(False, "--allow-download", help="Allow fetching --model from a hub."),
    json_out: bool = typer.Option(False, "--json", help="Print the report as JSON."),
) -> None:
    """Evaluate with the paper's metrics (Hungarian-matched BBox IoU, category, distance, orientation errors)."""
    _quiet_transformers()
    from afsp.perception.vlm.evaluate import evaluate_dataset

    try:
        report = evaluate_dataset(data, model=model, split=split, limit=limit, batch_size=batch_size,
                                  oracle=oracle, distance_threshold=distance_threshold,
                                  max_new_tokens=max_new_tokens, trust_remote_code=trust_remote_code,
                                  allow_download=allow_download)
    except _library_errors() as exc:
        _one_line(exc)
    if json_out:
        print_json(report.to_dict())
        return
    typer.echo(f"{report.data} [{report.split}], {report.frames} frames")
    typer.echo(f"{'row':<8} {'IoU %':>7} {'cat err %':>9} {'dist m':>7} {'orient deg':>10} {'dist>thr %':>10} "
               f"{'recall':>7} {'parse err':>9}")
    for name, m in report.rows.items():
        def pct(value: float) -> str:
            return "-" if value != value else f"{100 * value:.2f}"

        def num(value: float) -> str:
            return "-" if value != value else f"{value:.3f}"

        typer.echo(f"{name:<8} {pct(m.bbox_iou):>7} {pct(m.category_error):>9} {num(m.distance_error):>7} "
                   f"{num(m.orientation_error):>10} {pct(m.distance_error_rate):>10} {num(m.recall):>7} "
                   f"{m.parse_errors:>9}")


@vlm_app.command("detect")
@user_errors
def vlm_detect(
    model: str = typer.Option(..., "--model", help="Checkpoint directory (or a hub id with --allow-download)."),
    image: Path | None = typer.Option(None, "--image", help="A camera frame to read."),
    scenario: str | None = typer.Option(None, "--scenario", "-s", help="Or: render this scenario's frame."),
    x: float | None = typer.Option(None, "--x", help="Ego position along the road [m] for --scenario."),
    renderer: str = typer.Option("auto", "--renderer", help=_RENDERER_HELP),
    max_new_tokens: int = typer.Option(512, "--max-new-tokens", min=1, help="Generation budget."),
    trust_remote_code: bool = typer.Option(False, "--trust-remote-code", help="Allow a checkpoint's own code."),
    allow_download: bool = typer.Option(False, "--allow-download", help="Allow fetching --model from a hub."),
    json_out: bool = typer.Option(False, "--json", help="Print the topology, raw text and parse errors as JSON."),
) -> None:
    """Read one frame with the VLM and print the topology graph it gives."""
    _quiet_transformers()
    from PIL import Image

    from afsp.perception.vlm.inference import VlmDetector

    if (image is None) == (scenario is None):
        raise ValueError("--image/--scenario: expected exactly one of them")
    try:
        detector = VlmDetector(model, renderer=renderer, max_new_tokens=max_new_tokens,
                               trust_remote_code=trust_remote_code, allow_download=allow_download)
        if image is not None:
            with Image.open(image) as frame:
                detection = detector.detect_image(frame.convert("RGB"))
        else:
            from afsp.perception.detector import ego_from_scenario, objects_from_scenario
            from afsp.scenario import load_scenario

            loaded = load_scenario(scenario)  # type: ignore[arg-type]
            detector.set_road(loaded.road)
            detection = detector.detect_image(detector.render(objects_from_scenario(loaded),
                                                              ego_from_scenario(loaded, x=x)))
            detector.close()
    except _library_errors() as exc:
        _one_line(exc)
    if json_out:
        print_json({"topology": detection.graph.model_dump(mode="json"), "text": detection.text,
                    "parse_errors": list(detection.parse_errors), "latency_s": detection.latency_s})
        return
    typer.echo(detection.graph.to_text() or "(no objects)")
    if detection.parse_errors:
        typer.echo(f"{len(detection.parse_errors)} malformed line(s) dropped: {detection.parse_errors[0]}", err=True)


@vlm_app.command("compare")
@user_errors
def vlm_compare(
    model: str = typer.Option(..., "--model", help="Starting checkpoint."),
    data: Path = typer.Option(..., "--data", help="Dataset directory."),
    out: Path = typer.Option(Path("runs/vlm-compare"), "--out", "-o", help="One subdirectory per strategy."),
    epochs: int = typer.Option(12, "--epochs", min=1, help="Epochs per stage."),
    lr: float = typer.Option(8e-5, "--lr", help="Peak learning rate."),
    batch_size: int = typer.Option(4, "--batch-size", min=1, help="Frames per device per step."),
    max_steps: int | None = typer.Option(None, "--max-steps", help="Optimizer steps per stage at most."),
    max_new_tokens: int = typer.Option(512, "--max-new-tokens", min=1, help="Generation budget in evaluation."),
    precision: str = PRECISION_OPTION,
    json_out: bool = typer.Option(False, "--json", help="Print the comparison as JSON."),
) -> None:
    """The paper's strategy comparison: vision-only, full-parameter and two-stage fine-tuning, then eval."""
    check_out_dir(out)
    _quiet_transformers()
    from afsp.perception.vlm.train import TrainConfig, compare_strategies

    config = TrainConfig(epochs=epochs, learning_rate=lr, batch_size=batch_size, max_steps=max_steps,
                         precision=precision)
    try:
        rows = compare_strategies(model, data, out, config, max_new_tokens=max_new_tokens)
    except _library_errors() as exc:
        _one_line(exc)
    (out / "compare.json").write_text(json.dumps(rows, indent=2) + "\n", encoding="utf-8")
    if json_out:
        print_json(rows)
        return
    for name, row in rows.items():
        m = row["metrics"]
        typer.echo(f"{name:<15} IoU {m['bbox_iou']}  cat err {m['category_error']}  dist {m['distance_error']}  "
                   f"recall {m['recall']}  parse errors {m['parse_errors']}")
