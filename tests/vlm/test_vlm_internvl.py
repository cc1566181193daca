"""InternVL ``-hf`` (native ``InternVLForConditionalGeneration``) on a tiny random checkpoint: save → reload with
the native classes → tiled image tokens → generate → parse, the stage-1 freeze, and the training labels.
No downloads: everything is built here from configs."""

import json
import os

import pytest

os.environ["HF_HUB_OFFLINE"] = "1"
os.environ["HF_HUB_DISABLE_PROGRESS_BARS"] = "1"
torch = pytest.importorskip("torch")
pytest.importorskip("transformers")

from PIL import Image  # noqa: E402
from typer.testing import CliRunner  # noqa: E402

from afsp.cli.main import app  # noqa: E402
from afsp.perception.vlm.dataset import DatasetOptions, build_dataset, load_records  # noqa: E402
from afsp.perception.vlm.inference import VlmDetector  # noqa: E402
from afsp.perception.vlm.model_io import load_checkpoint  # noqa: E402
from afsp.perception.vlm.prompts import user_message  # noqa: E402
from afsp.perception.vlm.tiny import build_tiny_checkpoint  # noqa: E402
from afsp.perception.vlm.train import IGNORE_INDEX, encode_batch, parameter_group, set_stage  # noqa: E402


@pytest.fixture(scope="module")
def internvl(tmp_path_factory):
    return build_tiny_checkpoint(tmp_path_factory.mktemp("vlm_internvl") / "ckpt", "internvl", seed=0)


@pytest.fixture(scope="module")
def loaded(internvl):
    return load_checkpoint(internvl)


def test_reload_uses_the_native_internvl_classes_and_keeps_the_tile_token_count(internvl, loaded):
    assert loaded.family == "internvl"
    assert type(loaded.model).__name__ == "InternVLForConditionalGeneration"
    # 56 px tiles of 14 px patches, pixel-shuffled by 0.5: (56 / 14)² / 4 = 4 tokens a tile.
    assert json.loads((internvl / "processor_config.json").read_text())["image_seq_length"] == 4
    assert loaded.processor.image_seq_length == 4
    processor = loaded.processor
    prompt = processor.apply_chat_template([user_message()], add_generation_prompt=True, tokenize=False)
    inputs = processor(text=[prompt], images=[Image.new("RGB", (300, 80))], return_tensors="pt")
    tiles = inputs["pixel_values"].shape[0]
    assert tiles > 1  # a wide frame is cut into tiles (plus a thumbnail)
    ids = inputs["input_ids"][0].tolist()
    tokenizer = processor.tokenizer
    assert ids.count(tokenizer.convert_tokens_to_ids("<IMG_CONTEXT>")) == 4 * tiles
    assert ids.count(tokenizer.convert_tokens_to_ids("<img>")) == 1
    assert ids.count(loaded.model.config.image_token_id) == 4 * tiles


def test_tiny_internvl_generates_and_its_garbage_becomes_counted_parse_errors(loaded):
    detector = VlmDetector(loaded, max_new_tokens=12)
    frames = [Image.new("RGB", (112, 84), (90, 90, 90)), Image.new("RGB", (300, 80), (20, 120, 20))]
    detections = detector.detect_images(frames)  # differently tiled frames in one padded batch
    detections.append(detector.detect_image(frames[0]))
    assert detector.frames == 3
    lines = [sum(1 for line in d.text.split("\n") if line.strip()) for d in detections]
    assert all(n >= 1 for n in lines), [d.text for d in detections]
    for detection, n in zip(detections, lines, strict=True):
        assert len(detection.parse_errors) == n and detection.graph.nodes == ()
    assert detector.parse_errors == sum(lines) and detector.frames_with_parse_errors == 3
    # Greedy decoding: the same frame alone and in a left-padded batch gives the same answer.
    assert detections[2].text == detections[0].text


def test_stage_one_freezes_exactly_the_internvl_language_model(loaded):
    model = loaded.model
    counts = set_stage(model, 1)
    prefixes = {"model.vision_tower.": "vision", "model.multi_modal_projector.": "projector",
                "model.language_model.": "language", "lm_head.": "language"}
    seen = set()
    for name, param in model.named_parameters():
        expected = next(group for prefix, group in prefixes.items() if name.startswith(prefix))
        assert parameter_group(name) == expected, name
        assert param.requires_grad == (expected != "language"), name
        seen.add(expected)
    assert seen == {"vision", "projector", "language"}
    assert counts["language"][0] == 0 and counts["language"][1] > 0
    assert counts["vision"][0] == counts["vision"][1] > 0
    assert counts["projector"][0] == counts["projector"][1] > 0
    set_stage(model, 2)
    assert all(p.requires_grad for p in model.parameters())


def test_labels_keep_the_answer_despite_internvls_left_padding_default(loaded, tmp_path):
    build_dataset(tmp_path, DatasetOptions(frames=4, seed=5, test_fraction=0.25, width=112, height=84))
    records = load_records(tmp_path, "train")
    batch = encode_batch(loaded.processor, records, tmp_path)
    assert (batch["attention_mask"] == 0).any()  # rows of different lengths: padding is exercised
    assert (batch["attention_mask"][:, 0] == 1).all()  # padded on the right, where the mask expects it
    tokenizer = loaded.processor.tokenizer
    for row, record in enumerate(records):
        kept = batch["labels"][row][batch["labels"][row] != IGNORE_INDEX]
        assert tokenizer.decode(kept, skip_special_tokens=True).strip() == record.answer()


def test_cli_tiny_accepts_the_internvl_family(tmp_path):
    result = CliRunner().invoke(app, ["vlm", "tiny", "--out", str(tmp_path / "ivl"), "--family", "internvl",
                                      "--json"])
    assert result.exit_code == 0, result.output
    assert json.loads(result.stdout)["family"] == "internvl"
    assert json.loads((tmp_path / "ivl" / "config.json").read_text())["model_type"] == "internvl"
    result = CliRunner().invoke(app, ["vlm", "tiny", "--out", str(tmp_path / "x"), "--family", "llava"])
    assert result.exit_code == 2 and "internvl" in result.stderr
