"""The real VLM code path on tiny random models: dataset → two-stage training → save → reload → generate →
parse → eval, the detector factory, and the CLI. No downloads: everything is built here from configs."""

import os

import pytest

os.environ["HF_HUB_OFFLINE"] = "1"
os.environ["HF_HUB_DISABLE_PROGRESS_BARS"] = "1"
torch = pytest.importorskip("torch")
pytest.importorskip("transformers")

from typer.testing import CliRunner  # noqa: E402

from afsp.cli.main import app  # noqa: E402
from afsp.perception.detector import (  # noqa: E402
    OracleDetector,
    ego_from_scenario,
    make_detector,  # noqa: E402
    objects_from_scenario,
)
from afsp.perception.topology import TopologyGraph  # noqa: E402
from afsp.perception.vlm.dataset import DatasetOptions, build_dataset, load_records  # noqa: E402
from afsp.perception.vlm.evaluate import evaluate_dataset  # noqa: E402
from afsp.perception.vlm.inference import VlmDetector  # noqa: E402
from afsp.perception.vlm.model_io import CheckpointError, load_checkpoint  # noqa: E402
from afsp.perception.vlm.tiny import build_tiny_checkpoint  # noqa: E402
from afsp.perception.vlm.train import (  # noqa: E402
    IGNORE_INDEX,
    TrainConfig,
    encode_batch,
    parameter_group,
    set_stage,
    train,
)
from afsp.scenario import load_scenario  # noqa: E402

TWO_STEPS = dict(epochs=1, max_steps=2, batch_size=2, learning_rate=1e-2)


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    return build_tiny_checkpoint(tmp_path_factory.mktemp("vlm_tiny") / "ckpt", "qwen2_vl", seed=0)


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    out = tmp_path_factory.mktemp("vlm_data")
    build_dataset(out, DatasetOptions(frames=6, seed=5, test_fraction=0.34, width=112, height=84))
    return out


def _groups(model):
    return {g: {n: p.detach().clone() for n, p in model.named_parameters() if parameter_group(n) == g}
            for g in ("vision", "projector", "language")}


def _changed(before, after):
    return any(not torch.equal(before[n], after[n]) for n in before)


@pytest.fixture(scope="module")
def stage1(tiny, data, tmp_path_factory):
    out = tmp_path_factory.mktemp("vlm_run1")
    return train(tiny, data, out, TrainConfig(stage="1", **TWO_STEPS))


def test_stage_one_freezes_exactly_the_language_model(tiny):
    model = load_checkpoint(tiny).model
    counts = set_stage(model, 1)
    for name, param in model.named_parameters():
        assert param.requires_grad == (parameter_group(name) != "language"), name
    assert counts["language"][0] == 0 and counts["language"][1] > 0
    assert counts["projector"][0] == counts["projector"][1] > 0
    set_stage(model, 2)
    assert all(p.requires_grad for p in model.parameters())


def test_labels_mask_the_prompt_and_keep_the_answer(tiny, data):
    loaded = load_checkpoint(tiny)
    records = load_records(data, "train")[:2]
    batch = encode_batch(loaded.processor, records, data)
    tokenizer = loaded.processor.tokenizer
    for row, record in enumerate(records):
        kept = batch["labels"][row][batch["labels"][row] != IGNORE_INDEX]
        assert tokenizer.decode(kept, skip_special_tokens=True).strip() == record.answer()


def test_stage_one_training_changes_vision_but_not_language_weights(tiny, stage1):
    before = _groups(load_checkpoint(tiny).model)
    after = _groups(load_checkpoint(stage1.best).model)
    assert stage1.stages[0].steps == 2
    assert _changed(before["vision"], after["vision"]) and _changed(before["projector"], after["projector"])
    assert not _changed(before["language"], after["language"])


def test_stage_two_training_changes_the_language_weights(stage1, data, tmp_path):
    result = train(stage1.best, data, tmp_path / "run2", TrainConfig(stage="2", **TWO_STEPS))
    before = _groups(load_checkpoint(stage1.best).model)
    after = _groups(load_checkpoint(result.best).model)
    assert _changed(before["language"], after["language"])
    assert (tmp_path / "run2" / "summary.json").exists() and (tmp_path / "run2" / "train_log.jsonl").exists()


def test_garbage_from_random_weights_becomes_missed_objects_and_counted_parse_errors(stage1, data):
    report = evaluate_dataset(data, model=stage1.best, max_new_tokens=12, batch_size=2)
    vlm, oracle = report.rows["vlm"], report.rows["oracle"]
    assert vlm.frames == report.frames == len(load_records(data, "test")) > 0
    assert vlm.true_objects > 0 and vlm.matched == 0
    assert vlm.parse_errors >= 1 and vlm.frames_with_parse_errors >= 1
    # The oracle row: the same frames, everything found, noise only in distance and bearing.
    assert oracle.matched == oracle.true_objects == vlm.true_objects
    assert oracle.bbox_iou == pytest.approx(1.0)


def test_make_detector_gives_both_kinds_behind_one_interface(stage1):
    scenario = load_scenario("paper-s1")
    objects, ego = objects_from_scenario(scenario), ego_from_scenario(scenario)
    assert isinstance(make_detector("oracle"), OracleDetector)
    detector = make_detector(f"vlm:{stage1.best}", road=scenario.road, max_new_tokens=8, renderer="schematic")
    assert isinstance(detector, VlmDetector)
    graph = detector.detect(objects, ego)
    assert isinstance(graph, TopologyGraph)
    assert detector.frames == 1 and detector.parse_errors >= 0
    with pytest.raises(ValueError, match="--detector"):
        make_detector("yolo")


def test_a_hub_id_is_refused_unless_downloads_are_allowed(tmp_path):
    with pytest.raises(CheckpointError, match="--allow-download"):
        load_checkpoint("Qwen/Qwen2-VL-2B-Instruct")
    (tmp_path / "empty").mkdir()
    with pytest.raises(CheckpointError, match="config.json"):
        load_checkpoint(tmp_path / "empty")


def test_qwen2_5_vl_tiny_checkpoint_generates(tmp_path):
    path = build_tiny_checkpoint(tmp_path / "q25", "qwen2_5_vl")
    detector = VlmDetector(path, max_new_tokens=6)
    from PIL import Image

    detection = detector.detect_image(Image.new("RGB", (112, 84), (90, 90, 90)))
    assert isinstance(detection.graph, TopologyGraph) and isinstance(detection.text, str)


def test_lora_stage_two_saves_a_plain_merged_checkpoint(stage1, data, tmp_path):
    pytest.importorskip("peft")
    result = train(stage1.best, data, tmp_path / "lora", TrainConfig(stage="2", lora=True, lora_rank=2,
                                                                      **TWO_STEPS))
    stage = result.stages[0]
    assert stage.trainable["language"][0] > 0  # the adapters
    assert stage.trainable["language"][0] < stage.trainable["language"][1] / 2  # not the base weights
    reloaded = load_checkpoint(result.best).model
    assert not any("lora_" in n for n, _ in reloaded.named_parameters())
    before = _groups(load_checkpoint(stage1.best).model)
    assert _changed(before["language"], _groups(reloaded)["language"])


def test_cli_train_and_eval_print_json_and_user_errors_are_one_line(stage1, data, tmp_path):
    runner = CliRunner()
    result = runner.invoke(app, ["vlm", "eval", "--model", stage1.best, "--data", str(data), "--json",
                                 "--max-new-tokens", "4"])
    assert result.exit_code == 0, result.output
    assert '"parse_errors"' in result.stdout and '"oracle"' in result.stdout
    out = tmp_path / "train-out"
    result = runner.invoke(app, ["vlm", "train", "--model", str(tmp_path / "nope"), "--data", str(data),
                                 "--out", str(out)])
    assert result.exit_code == 2
    assert result.stderr.strip().count("\n") == 0 and "--allow-download" in result.stderr
    result = runner.invoke(app, ["vlm", "train", "--model", stage1.best, "--data", str(data), "--stage", "3",
                                 "--out", str(out)])
    assert result.exit_code == 2 and "--stage" in result.stderr
    assert not out.exists()  # a refused training leaves no output folder behind


def test_cli_compare_runs_the_three_strategies_and_the_oracle_row(tiny, data, tmp_path):
    import json

    result = CliRunner().invoke(app, ["vlm", "compare", "--model", str(tiny), "--data", str(data), "--out",
                                      str(tmp_path / "cmp"), "--epochs", "1", "--max-steps", "1", "--batch-size", "2",
                                      "--max-new-tokens", "4", "--json"])
    assert result.exit_code == 0, result.output
    report = json.loads(result.stdout)
    assert "oracle" in report and report["oracle"]["metrics"]["bbox_iou"] > 0.9
    strategies = {name for name in report if name != "oracle"}
    assert len(strategies) == 3
    for name in strategies:
        assert report[name]["metrics"]["frames"] >= 1
