"""The trainer's multi-process and precision paths on the CPU: ``torchrun`` and ``accelerate launch`` with two
gloo processes through the CLI, as a user runs them on GPUs, and the bf16 modes (bf16 runs on the CPU too)."""

import json
import math
import os
import socket
import subprocess
import sys

import pytest
from hypothesis import given
from hypothesis import strategies as st

os.environ["HF_HUB_OFFLINE"] = "1"
torch = pytest.importorskip("torch")
pytest.importorskip("transformers")
safetensors_torch = pytest.importorskip("safetensors.torch")

from typer.testing import CliRunner  # noqa: E402

from afsp.cli.main import app  # noqa: E402
from afsp.perception.vlm.dataset import DatasetOptions, build_dataset, load_records  # noqa: E402
from afsp.perception.vlm.tiny import build_tiny_checkpoint  # noqa: E402
from afsp.perception.vlm.train import TrainConfig, rank_shard, resolve_precision, train  # noqa: E402

LAUNCH_TIMEOUT_S = 240
"""A rank waiting on a collective that never comes hangs forever; the timeout turns that into a failure."""


@given(n=st.integers(1, 60), world=st.integers(1, 8))
def test_rank_shards_are_equal_length_and_cover_the_epoch(n, world):
    order = list(range(n))
    shards = [rank_shard(order, world, rank) for rank in range(world)]
    assert {len(s) for s in shards} == {math.ceil(n / world)}
    assert set().union(*map(set, shards)) == set(order)
    if n % world == 0:
        assert sorted(i for s in shards for i in s) == order


def test_single_process_shard_is_the_order_itself():
    assert rank_shard([3, 1, 2], 1, 0) == [3, 1, 2]


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    return build_tiny_checkpoint(tmp_path_factory.mktemp("ddp_tiny") / "ckpt", "qwen2_vl", seed=1)


def _dataset(tmp_path_factory, frames):
    out = tmp_path_factory.mktemp(f"ddp_data{frames}")
    build_dataset(out, DatasetOptions(frames=frames, seed=11, test_fraction=0.0, width=112, height=84))
    return out


@pytest.fixture(scope="module")
def four_train(tmp_path_factory):
    """Five train frames: four to train on, one held out for validation, so two ranks get two each."""
    data = _dataset(tmp_path_factory, 5)
    assert len(load_records(data, "train")) == 5
    return data


@pytest.fixture(scope="module")
def three_train(tmp_path_factory):
    """Four train frames: three to train on, an odd number for two ranks."""
    data = _dataset(tmp_path_factory, 4)
    assert len(load_records(data, "train")) == 4
    return data


def _launch(launcher, tiny, data, out, *extra):
    command = [sys.executable, "-m", *launcher, "-m", "afsp.cli.main", "vlm", "train", "--model", str(tiny),
               "--data", str(data), "--out", str(out), "--device", "cpu", "--json", *extra]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    done = subprocess.run(command, capture_output=True, text=True, timeout=LAUNCH_TIMEOUT_S, env=env)
    assert done.returncode == 0, done.stderr[-3000:]
    return json.loads(done.stdout)


def _weights(path):
    return safetensors_torch.load_file(str(path / "model.safetensors"))


def _free_port():
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return str(probe.getsockname()[1])


TORCHRUN = ("torch.distributed.run", "--standalone", "--nproc-per-node", "2")


def test_torchrun_two_ranks_equal_one_process_accumulating_their_batches(tiny, four_train, tmp_path):
    """DDP averages the two ranks' gradients; one process accumulating the same two frames per step must end
    at the same weights. A rank that stepped on its own gradients, or a shard that dealt the frames
    differently, would not."""
    options = ["--stage", "both", "--epochs", "1", "--batch-size", "1", "--lr", "1e-3"]
    summary = _launch(TORCHRUN, tiny, four_train, tmp_path / "ddp", *options)
    assert summary["world_size"] == 2 and summary["precision"] == "fp32"
    assert [s["steps"] for s in summary["stages"]] == [2, 2]
    single = train(tiny, four_train, tmp_path / "single",
                   TrainConfig(stage="both", epochs=1, batch_size=1, grad_accum=2, learning_rate=1e-3,
                               device="cpu"))
    assert single.world_size == 1
    ddp, alone, start = _weights(tmp_path / "ddp" / "best"), _weights(tmp_path / "single" / "best"), _weights(tiny)
    assert ddp.keys() == alone.keys()
    assert max(float((ddp[k] - alone[k]).abs().max()) for k in ddp) < 1e-5
    assert max(float((ddp[k] - start[k]).abs().max()) for k in ddp) > 1e-4


def test_accelerate_launch_with_an_odd_number_of_frames_finishes(tiny, three_train, tmp_path):
    pytest.importorskip("accelerate")
    launcher = ("accelerate.commands.launch", "--multi_gpu", "--num_processes", "2", "--num_machines", "1",
                "--mixed_precision", "no", "--dynamo_backend", "no", "--main_process_port", _free_port())
    summary = _launch(launcher, tiny, three_train, tmp_path / "run", "--stage", "1", "--epochs", "2",
                      "--batch-size", "1")
    assert summary["world_size"] == 2
    # ceil(3 / 2) = 2 frames per rank per epoch, batch 1: two steps an epoch on both ranks.
    assert summary["stages"][0]["steps"] == 4
    assert (tmp_path / "run" / "best" / "model.safetensors").exists()


def _linear_output_dtypes(run):
    seen = set()

    def record(module, _inputs, output):
        if isinstance(module, torch.nn.Linear) and isinstance(output, torch.Tensor):
            seen.add(output.dtype)

    handle = torch.nn.modules.module.register_module_forward_hook(record)
    try:
        result = run()
    finally:
        handle.remove()
    return result, seen


@pytest.mark.parametrize("precision, compute, stored", [
    ("fp32", {torch.float32}, torch.float32),
    ("bf16-mixed", {torch.bfloat16}, torch.float32),
    ("bf16", {torch.bfloat16}, torch.bfloat16),
])
def test_precisions_compute_and_store_in_their_dtypes(tiny, three_train, tmp_path, precision, compute, stored):
    config = TrainConfig(stage="2", epochs=1, max_steps=2, batch_size=2, learning_rate=1e-2, precision=precision,
                         device="cpu")
    result, dtypes = _linear_output_dtypes(lambda: train(tiny, three_train, tmp_path, config))
    assert result.precision == precision
    assert dtypes == compute
    history = result.stages[0].history[0]
    assert math.isfinite(history["train_loss"]) and math.isfinite(history["val_loss"])
    after, before = _weights(tmp_path / "best"), _weights(tiny)
    assert {t.dtype for t in after.values()} == {stored}
    assert any(not torch.equal(after[k].float(), before[k].float()) for k in after)


def test_auto_precision_is_fp32_on_the_cpu_and_bad_names_are_refused():
    assert resolve_precision("auto", "cpu") == "fp32"
    assert resolve_precision("bf16", "cpu") == "bf16"
    with pytest.raises(ValueError, match="--precision"):
        TrainConfig(precision="fp16")
    with pytest.raises(ValueError, match="--device"):
        TrainConfig(device="tpu")


def test_cli_rejects_an_unknown_precision_in_one_line(tiny, three_train, tmp_path):
    result = CliRunner().invoke(app, ["vlm", "train", "--model", str(tiny), "--data", str(three_train),
                                      "--out", str(tmp_path), "--precision", "half"])
    assert result.exit_code == 2
    assert "--precision" in result.output and "Traceback" not in result.output
