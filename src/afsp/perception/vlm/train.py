"""Two-stage fine-tuning of a VLM topology detector (the paper's recipe), plain PyTorch.

Stage 1 trains the vision tower and the projector (Qwen2-VL's ``merger``, InternVL's
``multi_modal_projector``) with the language model frozen; stage 2 trains all parameters (or, with
``lora=True``, the vision side fully and LoRA adapters on the language model, merged into the weights when a
checkpoint is saved, so checkpoints always load with the native classes). ``stage="both"`` runs stage 1 and
then stage 2 from stage 1's best checkpoint: the paper's two-stage strategy; ``1`` alone is the vision-only
strategy and ``2`` alone full-parameter fine-tuning.

Loss: next-token cross-entropy on the assistant answer only — the prompt (template, image tokens, question)
and padding are masked with −100. Defaults from the paper: 12 epochs per stage, learning rate 8e-5 (AdamW,
linear warm-up then linear decay). After every epoch: validation loss on a held-out share of the train split,
a checkpoint, and the best one by the validation metric (``loss``, or ``iou`` = Σ IoU / true objects from
generation) kept as ``stage{N}/best``; the final best is ``best``.

Devices and scale. ``precision``: ``bf16-mixed`` keeps float32 master weights and optimizer state and runs
forward and backward under bf16 autocast (the default on a GPU with bf16); ``bf16`` holds the weights
themselves in bf16 (half the memory, but an AdamW step smaller than 2⁻⁸ of a weight is rounded away);
``fp32`` (the default on the CPU). Under ``torchrun`` or ``accelerate launch`` (``WORLD_SIZE`` > 1) it
initialises ``torch.distributed`` itself (NCCL on GPUs, gloo on the CPU), wraps the model in DDP, gives every
rank an equal share of each epoch and saves on rank 0 only — the same command line on one GPU or several (the
paper used 4 × A100).
"""

from __future__ import annotations

import copy
import json
import logging
import math
import os
import shutil
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from PIL import Image

from afsp.perception.vlm.dataset import FrameRecord, load_records
from afsp.perception.vlm.model_io import CheckpointError, LoadedModel, load_checkpoint, save_checkpoint
from afsp.perception.vlm.prompts import strip_image_paths

log = logging.getLogger(__name__)

EPOCHS = 12
"""Epochs per stage (the paper's setting)."""
LEARNING_RATE = 8e-5
"""Peak learning rate (the paper's setting)."""
STAGES = ("1", "2", "both")
PRECISIONS = ("auto", "bf16-mixed", "bf16", "fp32")
STRATEGIES = {"vision-only": "1", "full-parameter": "2", "two-stage": "both"}
"""The paper's strategy comparison: name → stage option."""
LORA_TARGETS = r".*language_model.*\.(q_proj|k_proj|v_proj|o_proj|gate_proj|up_proj|down_proj)"
"""Modules that get LoRA adapters with ``lora=True`` (the language model's linear layers)."""
IGNORE_INDEX = -100


@dataclass(frozen=True)
class TrainConfig:
    """Options of a fine-tuning run; defaults are the paper's where it gives them."""

    stage: str = "both"
    epochs: int = EPOCHS
    learning_rate: float = LEARNING_RATE
    batch_size: int = 4
    """Frames per device per step."""
    grad_accum: int = 1
    weight_decay: float = 0.0
    warmup_ratio: float = 0.03
    max_steps: int | None = None
    """Optimizer steps per stage at most (cuts epochs short; for smoke tests)."""
    val_fraction: float = 0.1
    """Share of the train split held out for validation (at least one frame)."""
    select: str = "loss"
    """Validation metric that picks the best checkpoint: ``loss`` or ``iou``."""
    eval_frames: int = 32
    """Validation frames generated for ``select="iou"``."""
    lora: bool = False
    lora_rank: int = 16
    seed: int = 0
    keep_last: int = 1
    """Epoch checkpoints kept per stage besides ``best`` (0 keeps only best)."""
    precision: str = "auto"
    """``auto`` (bf16-mixed on a GPU with bf16, else fp32), ``bf16-mixed``, ``bf16`` or ``fp32``."""
    device: str | None = None
    """``cpu``, ``cuda`` or ``cuda:N``; None: this rank's GPU (``cuda:LOCAL_RANK``) when there is one."""

    def __post_init__(self) -> None:
        if self.stage not in STAGES:
            raise ValueError(f"--stage: expected one of {', '.join(STAGES)}, got {self.stage!r}")
        if self.precision not in PRECISIONS:
            raise ValueError(f"--precision: expected one of {', '.join(PRECISIONS)}, got {self.precision!r}")
        if self.device is not None and self.device != "cpu" and not self.device.startswith("cuda"):
            raise ValueError(f"--device: expected cpu, cuda or cuda:N, got {self.device!r}")
        if self.select not in ("loss", "iou"):
            raise ValueError(f"--select: expected loss or iou, got {self.select!r}")
        if self.epochs < 1 or self.batch_size < 1 or self.grad_accum < 1:
            raise ValueError("--epochs/--batch-size/--grad-accum: expected positive integers")
        if self.learning_rate <= 0.0:
            raise ValueError(f"--lr: expected a positive learning rate, got {self.learning_rate}")
        if self.max_steps is not None and self.max_steps < 1:
            raise ValueError(f"--max-steps: expected a positive integer, got {self.max_steps}")


@dataclass
class StageResult:
    stage: int
    best: str
    best_epoch: int
    best_metric: float
    """The selection metric of the best epoch (lower is better: loss, or −Σ IoU / true objects)."""
    steps: int
    trainable: dict[str, list[int]]
    """Parameter group → [trainable, total] parameter counts."""
    history: list[dict[str, Any]] = field(default_factory=list)


@dataclass
class TrainResult:
    best: str
    stages: list[StageResult]
    precision: str = "fp32"
    world_size: int = 1
    rank: int = 0
    """This process's rank: under torchrun every rank returns a result, and only rank 0's is reported."""

    def to_dict(self) -> dict[str, Any]:
        return {"best": self.best, "precision": self.precision, "world_size": self.world_size,
                "stages": [asdict(s) for s in self.stages]}


def parameter_group(name: str) -> str:
    """``language``, ``projector`` or ``vision`` for a parameter name of the supported families."""
    name = name.removeprefix("module.").removeprefix("base_model.model.")
    if "language_model" in name or name.startswith("lm_head"):
        return "language"
    if ".merger." in name or "multi_modal_projector" in name or name.startswith("mlp1."):
        return "projector"
    return "vision"


def set_stage(model: Any, stage: int) -> dict[str, list[int]]:
    """Freeze for a stage (1: language frozen; 2: all trainable, LoRA adapters aside); returns the counts."""
    counts: dict[str, list[int]] = {"vision": [0, 0], "projector": [0, 0], "language": [0, 0]}
    for name, param in model.named_parameters():
        group = parameter_group(name)
        if "lora_" in name:
            param.requires_grad_(stage == 2)
        elif group == "language":
            # With LoRA the base language weights stay frozen; the adapters carry stage 2's update.
            param.requires_grad_(stage == 2 and not getattr(model, "peft_config", None))
        else:
            param.requires_grad_(True)
        counts[group][1] += param.numel()
        counts[group][0] += param.numel() if param.requires_grad else 0
    return counts


def encode_batch(processor: Any, records: Sequence[FrameRecord], root: Path) -> dict[str, Any]:
    """Model inputs with ``labels``: the answer tokens; prompt and padding masked with −100."""
    images = []
    for record in records:
        with Image.open(root / record.image) as image:
            images.append(image.convert("RGB"))
    full, prompts = [], []
    for record in records:
        messages = strip_image_paths(record.messages)
        full.append(processor.apply_chat_template(messages, tokenize=False))
        prompts.append(processor.apply_chat_template(messages[:1], tokenize=False, add_generation_prompt=True))
        if not full[-1].startswith(prompts[-1]):
            raise ValueError(f"chat template: the prompt of frame {record.id} is not a prefix of its "
                             "conversation; the prompt mask needs a template where it is")
    # Explicit per call: a processor's own default (InternVL's is "left") overrides the tokenizer's attribute.
    processor.tokenizer.padding_side = "right"
    batch = processor(text=full, images=images, return_tensors="pt", padding=True, padding_side="right")
    prompt_lengths = processor(text=prompts, images=images, return_tensors="pt",
                               padding=True)["attention_mask"].sum(dim=1)
    labels = batch["input_ids"].clone()
    for row, length in enumerate(prompt_lengths.tolist()):
        labels[row, :length] = IGNORE_INDEX
    labels[batch["attention_mask"] == 0] = IGNORE_INDEX
    batch["labels"] = labels
    return dict(batch)


def _distributed(device: str) -> tuple[int, int, bool]:
    """(world size, rank, whether this call initialised torch.distributed) under torchrun / accelerate
    launch; (1, 0, False) in a plain process."""
    import torch
    import torch.distributed as dist

    world, rank = int(os.environ.get("WORLD_SIZE", "1")), int(os.environ.get("RANK", "0"))
    if world > 1 and not dist.is_initialized():
        cuda = device.startswith("cuda")
        if cuda:
            torch.cuda.set_device(torch.device(device))
        dist.init_process_group("nccl" if cuda else "gloo")
        return world, rank, True
    return world, rank, False


def training_device(requested: str | None) -> str:
    """The device this rank trains on: ``requested``, or its own GPU under a launcher, or the CPU."""
    import torch

    local = int(os.environ.get("LOCAL_RANK", "0"))
    if requested is None:
        return f"cuda:{local}" if torch.cuda.is_available() else "cpu"
    if requested.startswith("cuda") and not torch.cuda.is_available():
        raise ValueError(f"--device {requested}: no CUDA device is visible")
    return f"cuda:{local}" if requested == "cuda" else requested


def rank_shard(order: Sequence[int], world: int, rank: int) -> list[int]:
    """This rank's share of an epoch's order, every rank the same length (the order wraps around to pad, as
    torch's DistributedSampler does): DDP's gradient all-reduce is a collective, so a rank with one batch more
    than the others would wait for a partner that never comes."""
    order = list(order)
    if world == 1 or not order:
        return order
    per_rank = math.ceil(len(order) / world)
    padded = (order * math.ceil(per_rank * world / len(order)))[:per_rank * world]
    return padded[rank::world]


def _barrier(world: int) -> None:
    if world > 1:
        import torch.distributed as dist

        dist.barrier()


def split_validation(records: list[FrameRecord], fraction: float, seed: int) -> tuple[list, list]:
    """(train, validation): a seeded shuffle, at least one validation frame (the train set itself if < 2)."""
    if len(records) < 2:
        return records, records
    order = np.random.default_rng(seed).permutation(len(records))
    n_val = max(1, round(fraction * len(records)))
    val = [records[i] for i in order[:n_val]]
    return [records[i] for i in order[n_val:]], val


def resolve_precision(precision: str, device: str) -> str:
    """The concrete precision for ``device``; an explicit bf16 request on a device without bf16 is an error."""
    import torch

    cuda = device.startswith("cuda")
    bf16_ok = not cuda or torch.cuda.is_bf16_supported()
    if precision == "auto":
        return "bf16-mixed" if cuda and bf16_ok else "fp32"
    if precision != "fp32" and not bf16_ok:
        raise ValueError(f"--precision {precision}: this GPU has no bf16 support; use fp32")
    return precision


def _autocast(device: Any, precision: str) -> Any:
    import contextlib

    import torch

    if precision != "bf16-mixed":
        return contextlib.nullcontext()
    return torch.autocast(device_type=device.type, dtype=torch.bfloat16)


def _to_device(batch: dict[str, Any], device: Any, dtype: Any) -> dict[str, Any]:
    out = {}
    for key, value in batch.items():
        if hasattr(value, "to"):
            value = value.to(device)
            if key == "pixel_values":
                value = value.to(dtype)
        out[key] = value
    return out


def validation_loss(model: Any, processor: Any, records: list[FrameRecord], root: Path, batch_size: int,
                    precision: str = "fp32") -> float:
    """Mean next-token loss over the answer tokens of ``records``."""
    import torch

    dtype = next(model.parameters()).dtype
    device = next(model.parameters()).device
    total, tokens = 0.0, 0
    model.eval()
    with torch.inference_mode():
        for start in range(0, len(records), batch_size):
            batch = _to_device(encode_batch(processor, records[start:start + batch_size], root), device, dtype)
            n = int((batch["labels"][:, 1:] != IGNORE_INDEX).sum())
            with _autocast(device, precision):
                loss = model(**batch).loss
            total += float(loss) * n
            tokens += n
    model.train()
    return total / max(1, tokens)


def _apply_lora(model: Any, rank: int) -> Any:
    try:
        from peft import LoraConfig, get_peft_model
    except ImportError:
        raise CheckpointError("--lora: needs peft (pip install peft)") from None
    config = LoraConfig(r=rank, lora_alpha=2 * rank, lora_dropout=0.05, target_modules=LORA_TARGETS)
    return get_peft_model(model, config)


def _save(model: Any, processor: Any, out: Path) -> None:
    if getattr(model, "peft_config", None):
        # Merged copy: checkpoints stay plain transformers checkpoints; training goes on with the adapters.
        model = copy.deepcopy(model).merge_and_unload()
    save_checkpoint(model, processor, out)


def _train_stage(loaded: LoadedModel, stage: int, train_records: list[FrameRecord], val_records: list[FrameRecord],
                 root: Path, out: Path, config: TrainConfig, precision: str, world: int, rank: int,
                 progress: Callable[[dict[str, Any]], None] | None) -> StageResult:
    import torch

    model = loaded.model
    if config.lora and stage == 2:
        model = _apply_lora(model, config.lora_rank)
    trainable = set_stage(model, stage)
    params = [p for p in model.parameters() if p.requires_grad]
    optimizer = torch.optim.AdamW(params, lr=config.learning_rate, weight_decay=config.weight_decay)
    per_rank = math.ceil(len(train_records) / world)
    steps_per_epoch = max(1, math.ceil(per_rank / (config.batch_size * config.grad_accum)))
    total_steps = steps_per_epoch * config.epochs
    if config.max_steps is not None:
        total_steps = min(total_steps, config.max_steps)
    warmup = max(1, round(config.warmup_ratio * total_steps))

    def schedule(step: int) -> float:
        if step < warmup:
            return (step + 1) / warmup
        return max(0.0, (total_steps - step) / max(1, total_steps - warmup))

    scheduler = torch.optim.lr_scheduler.LambdaLR(optimizer, schedule)
    net = model
    if world > 1:
        from torch.nn.parallel import DistributedDataParallel

        device_ids = [model.device.index] if model.device.type == "cuda" else None
        net = DistributedDataParallel(model, device_ids=device_ids)
    dtype = next(model.parameters()).dtype
    device = next(model.parameters()).device
    stage_dir = out / f"stage{stage}"
    result = StageResult(stage, str(stage_dir / "best"), 0, math.inf, 0, trainable)
    model.train()
    step = 0
    for epoch in range(1, config.epochs + 1):
        started = time.perf_counter()
        order = np.random.default_rng([config.seed, stage, epoch]).permutation(len(train_records))
        mine = [train_records[i] for i in rank_shard(order, world, rank)]
        losses: list[float] = []
        micro = 0
        for start in range(0, len(mine), config.batch_size):
            batch = _to_device(encode_batch(loaded.processor, mine[start:start + config.batch_size], root),
                               device, dtype)
            with _autocast(device, precision):
                loss = net(**batch).loss
            (loss / config.grad_accum).backward()
            losses.append(float(loss.detach()))
            micro += 1
            if micro % config.grad_accum == 0:
                optimizer.step()
                scheduler.step()
                optimizer.zero_grad(set_to_none=True)
                step += 1
                if step >= total_steps:
                    break
        if micro % config.grad_accum != 0 and step < total_steps:
            optimizer.step()
            scheduler.step()
            optimizer.zero_grad(set_to_none=True)
            step += 1
        row: dict[str, Any] = {"stage": stage, "epoch": epoch, "steps": step,
                               "train_loss": float(np.mean(losses)) if losses else None,
                               "lr": scheduler.get_last_lr()[0]}
        row["val_loss"] = validation_loss(model, loaded.processor, val_records, root, config.batch_size, precision)
        metric = row["val_loss"]
        if config.select == "iou":
            row["val_iou_score"] = _iou_score(model, loaded, val_records[:config.eval_frames], root, config)
            metric = -row["val_iou_score"]
        row["seconds"] = time.perf_counter() - started
        result.history.append(row)
        if rank == 0:
            epoch_dir = stage_dir / f"epoch-{epoch:02d}"
            _save(model, loaded.processor, epoch_dir)
            if metric < result.best_metric:
                result.best_metric, result.best_epoch = metric, epoch
                shutil.rmtree(stage_dir / "best", ignore_errors=True)
                shutil.copytree(epoch_dir, stage_dir / "best")
            kept = sorted(stage_dir.glob("epoch-*"))
            for old in kept[:max(0, len(kept) - config.keep_last)]:
                shutil.rmtree(old, ignore_errors=True)
            with (out / "train_log.jsonl").open("a", encoding="utf-8") as handle:
                handle.write(json.dumps(row) + "\n")
            log.info("stage %d epoch %d: %s", stage, epoch, row)
        if progress and rank == 0:
            progress(row)
        _barrier(world)
        if step >= total_steps:
            break
    result.steps = step
    return result


def _iou_score(model: Any, loaded: LoadedModel, records: list[FrameRecord], root: Path, config: TrainConfig) -> float:
    from afsp.perception.vlm.evaluate import evaluate_vlm_records
    from afsp.perception.vlm.inference import VlmDetector

    detector = VlmDetector(LoadedModel(model, loaded.processor, loaded.family, loaded.source,
                                       tokenizer=loaded.tokenizer))
    metrics, _ = evaluate_vlm_records(detector, records, root, batch_size=config.batch_size, keep_samples=0)
    model.train()
    if metrics.true_objects == 0 or math.isnan(metrics.bbox_iou):
        return 0.0
    return metrics.bbox_iou * metrics.matched / metrics.true_objects


def train(model: str | Path, data_dir: str | Path, out: str | Path, config: TrainConfig, *,
          trust_remote_code: bool = False, allow_download: bool = False,
          progress: Callable[[dict[str, Any]], None] | None = None) -> TrainResult:
    """Fine-tune ``model`` on the train split of ``data_dir``; checkpoints under ``out`` (module docstring)."""
    import torch

    device = training_device(config.device)
    world, rank, owns_group = _distributed(device)
    torch.manual_seed(config.seed)
    root, out = Path(data_dir), Path(out)
    records = load_records(root, "train")
    if not records:
        raise ValueError(f"--data {root}: the train split is empty")
    train_records, val_records = split_validation(records, config.val_fraction, config.seed)
    precision = resolve_precision(config.precision, device)
    log.info("device %s, precision %s, world size %d", device, precision, world)
    stages = [1, 2] if config.stage == "both" else [int(config.stage)]
    source: str | Path = model
    results = []
    for stage in stages:
        loaded = load_checkpoint(source, trust_remote_code=trust_remote_code, allow_download=allow_download,
                                 device=device, dtype="bfloat16" if precision == "bf16" else "float32")
        if loaded.remote_code:
            raise CheckpointError(f"--model {model}: training needs a native checkpoint (Qwen2-VL, Qwen2.5-VL or "
                                  "InternVL -hf); remote-code checkpoints are inference-only here")
        out.mkdir(parents=True, exist_ok=True)  # only once there is a model to train: a typo leaves no folder
        result = _train_stage(loaded, stage, train_records, val_records, root, out, config, precision, world, rank,
                              progress)
        results.append(result)
        source = result.best
        del loaded
    final = out / "best"
    if rank == 0:
        shutil.rmtree(final, ignore_errors=True)
        shutil.copytree(results[-1].best, final)
        summary = TrainResult(str(final), results, precision=precision, world_size=world)
        (out / "summary.json").write_text(json.dumps(summary.to_dict(), indent=2) + "\n", encoding="utf-8")
    _barrier(world)
    if owns_group:
        import torch.distributed as dist

        dist.destroy_process_group()
    return TrainResult(str(final), results, precision=precision, world_size=world, rank=rank)


def compare_strategies(model: str | Path, data_dir: str | Path, out: str | Path, config: TrainConfig,
                       strategies: Sequence[str] = tuple(STRATEGIES), **eval_options: Any) -> dict[str, Any]:
    """Train each strategy (vision-only, full-parameter, two-stage) from ``model`` and evaluate it on the test
    split; returns {strategy: {"best": path, "metrics": {...}}} (the oracle row under ``"oracle"``)."""
    from afsp.perception.vlm.evaluate import evaluate_dataset

    rows: dict[str, Any] = {}
    for name in strategies:
        if name not in STRATEGIES:
            raise ValueError(f"--strategies: expected names from {', '.join(STRATEGIES)}, got {name!r}")
        result = train(model, data_dir, Path(out) / name, TrainConfig(**{**asdict(config),
                                                                          "stage": STRATEGIES[name]}))
        report = evaluate_dataset(data_dir, model=result.best, oracle=False, **eval_options)
        rows[name] = {"best": result.best, "metrics": report.rows["vlm"].to_dict()}
    rows["oracle"] = {"best": None,
                      "metrics": evaluate_dataset(data_dir, model=None, **eval_options).rows["oracle"].to_dict()}
    return rows
