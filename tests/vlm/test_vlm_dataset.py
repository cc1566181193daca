"""Dataset builder: informative frames, chat-format records, balanced layouts, a split, resumable builds."""

import json

import pytest

from afsp.perception.detector import NoiseModel, OracleDetector
from afsp.perception.vlm.dataset import (
    DatasetError,
    DatasetOptions,
    build_dataset,
    layouts,
    load_records,
)
from afsp.perception.vlm.prompts import QUESTION

OPTIONS = DatasetOptions(frames=10, seed=3, test_fraction=0.3, width=96, height=72, renderer="schematic")


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    out = tmp_path_factory.mktemp("vlm_dataset")
    return out, build_dataset(out, OPTIONS)


def test_every_frame_shows_an_object_and_its_truth_is_the_noiseless_oracle(dataset):
    root, manifest = dataset
    records = load_records(root, "all")
    assert len(records) == OPTIONS.frames == manifest["counts"]["frames"]
    oracle = OracleDetector(OPTIONS.camera(), NoiseModel.none())
    for record in records:
        assert record.topology.nodes
        assert oracle.detect(record.object_states(), record.ego_state()) == record.topology
        assert (root / record.image).exists()


def test_records_are_chat_conversations_with_the_topology_as_answer(dataset):
    root, _ = dataset
    line = (root / "train.jsonl").read_text().splitlines()[0]
    record = json.loads(line)
    user, assistant = record["messages"]
    assert user["role"] == "user" and assistant["role"] == "assistant"
    assert user["content"][0] == {"type": "image", "image": record["image"]}
    assert user["content"][1] == {"type": "text", "text": QUESTION}
    answer = assistant["content"][0]["text"]
    assert answer.startswith("<ref>") and "<box>[[" in answer


def test_layouts_are_balanced_and_the_split_partitions_the_frames(dataset):
    root, manifest = dataset
    counts = manifest["counts"]["layouts"]
    assert set(counts) == set(layouts())
    assert max(counts.values()) - min(counts.values()) <= 1
    train, test = load_records(root, "train"), load_records(root, "test")
    assert len(train) + len(test) == OPTIONS.frames and test and train
    assert not {r.id for r in train} & {r.id for r in test}


def test_an_interrupted_build_resumes_to_the_same_dataset(dataset, tmp_path):
    root, _ = dataset
    partial = tmp_path / "partial"
    small = OPTIONS.model_copy(update={"frames": 4})
    build_dataset(partial, small)
    # Simulate a kill: drop the manifest's completion and tear the last record in half.
    lines = (partial / "frames.jsonl").read_text().splitlines(keepends=True)
    (partial / "frames.jsonl").write_text("".join(lines[:2]) + lines[2][:40])
    with pytest.raises(DatasetError, match="other options"):
        build_dataset(partial, OPTIONS)  # different --frames: refused, not mixed
    # Same options as the full build: edit the manifest to the full options and resume.
    manifest = json.loads((partial / "manifest.json").read_text())
    manifest["options"] = OPTIONS.model_dump()
    (partial / "manifest.json").write_text(json.dumps(manifest))
    built = []
    build_dataset(partial, OPTIONS, progress=lambda done, total: built.append(done))
    assert built[0] == 2  # two intact records were kept
    for split in ("train", "test"):
        assert (partial / f"{split}.jsonl").read_text() == (root / f"{split}.jsonl").read_text()


def test_cli_dataset_build_and_render(tmp_path):
    from typer.testing import CliRunner

    from afsp.cli.main import app

    runner = CliRunner()
    result = runner.invoke(app, ["dataset", "build", "--frames", "3", "--out", str(tmp_path / "d"), "--width", "64",
                                 "--height", "48", "--renderer", "schematic", "--json"])
    assert result.exit_code == 0, result.output
    assert json.loads(result.stdout)["counts"]["frames"] == 3
    result = runner.invoke(app, ["render", "--scenario", "paper-s1", "--x", "5", "--out", str(tmp_path / "f.png"),
                                 "--width", "80", "--height", "60", "--json"])
    assert result.exit_code == 0, result.output
    assert (tmp_path / "f.png").exists() and json.loads(result.stdout)["topology"]["nodes"]
    result = runner.invoke(app, ["dataset", "build", "--frames", "3", "--out", str(tmp_path / "e"),
                                 "--renderer", "povray"])
    assert result.exit_code == 2 and "--renderer" in result.stderr
