"""Loading and saving VLM checkpoints with the native transformers classes (``[vlm]`` extra).

Supported natively: Qwen2-VL, Qwen2.5-VL and InternVL ``-hf`` checkpoints (``AutoModelForImageTextToText``).
The original InternVL2 checkpoints (``model_type`` ``internvl_chat``) run their own code from the checkpoint
and load only with ``trust_remote_code=True`` — an explicit opt-in, never a default.

Nothing is downloaded unless ``allow_download=True`` is passed with a hub id: a local directory is loaded
with ``local_files_only=True``, and a name that is not a local directory is an error otherwise.

Processors. Without torchvision the stock processors cannot be built (their video processor needs it), so
where ``AutoProcessor`` fails the processor is assembled from the checkpoint's tokenizer and (PIL) image
processor with ``video_processor=None`` through a small subclass; checkpoints are saved the same way
(tokenizer + image processor + chat template), which the stock ``AutoProcessor`` also reads where
torchvision is installed.
"""

from __future__ import annotations

import inspect
import json
import logging
from dataclasses import dataclass
from functools import cache
from pathlib import Path
from typing import Any

log = logging.getLogger(__name__)

NATIVE_FAMILIES = ("qwen2_vl", "qwen2_5_vl", "internvl")
"""``config.model_type`` values loaded with the native classes."""
REMOTE_CODE_FAMILIES = ("internvl_chat",)
"""``config.model_type`` values that need ``trust_remote_code``."""


class CheckpointError(ValueError):
    """A model path or hub id cannot be loaded as asked (message names the option and what to do)."""


@dataclass
class LoadedModel:
    """A model with its processor, ready for training or generation."""

    model: Any
    processor: Any
    family: str
    """``config.model_type`` of the checkpoint."""
    source: str
    """The path or hub id it was loaded from."""
    remote_code: bool = False
    tokenizer: Any = None
    """The tokenizer (for remote-code checkpoints, which have no processor)."""


def require_vlm() -> None:
    """Raise a one-line error when the ``[vlm]`` extra (torch, transformers) is missing."""
    try:
        import torch  # noqa: F401
        import transformers  # noqa: F401
    except ImportError as exc:
        raise CheckpointError(f"the VLM detector needs torch and transformers (pip install 'afsp[vlm]'): "
                              f"{exc}") from None


def resolve_source(model: str | Path, allow_download: bool) -> tuple[str, bool]:
    """(path or hub id, local_files_only) — refusing hub ids unless downloads are allowed."""
    path = Path(model).expanduser()
    if path.is_dir():
        if not (path / "config.json").exists():
            raise CheckpointError(f"--model {model}: directory has no config.json (not a transformers checkpoint)")
        return str(path), True
    if not allow_download:
        raise CheckpointError(f"--model {model}: no local checkpoint directory there; to fetch it as a hub id "
                              "pass --allow-download")
    return str(model), False


@cache
def _image_only_class(base: type) -> type:
    """A subclass of a stock processor that accepts ``video_processor=None``."""

    def check_argument_for_proper_class(self: Any, argument_name: str, argument: Any) -> Any:
        if argument is None and argument_name == "video_processor":
            return None  # image-only use: no video processor, hence no torchvision needed
        return base.check_argument_for_proper_class(self, argument_name, argument)

    return type(f"ImageOnly{base.__name__}", (base,), {
        "check_argument_for_proper_class": check_argument_for_proper_class,
        "_stock_class": base,
        "__doc__": f"{base.__name__} without a video processor (image-only, no torchvision).",
    })


def _processor_class(family: str) -> type:
    if family == "qwen2_vl":
        from transformers import Qwen2VLProcessor
        return Qwen2VLProcessor
    if family == "qwen2_5_vl":
        from transformers import Qwen2_5_VLProcessor
        return Qwen2_5_VLProcessor
    if family == "internvl":
        from transformers import InternVLProcessor
        return InternVLProcessor
    raise CheckpointError(f"model_type {family!r}: expected one of {', '.join(NATIVE_FAMILIES)}")


def image_only_processor(family: str, image_processor: Any, tokenizer: Any, **kwargs: Any) -> Any:
    """The family's processor built from a tokenizer and an image processor, without a video processor."""
    cls = _image_only_class(_processor_class(family))
    accepted = set(inspect.signature(cls.__init__).parameters)
    kwargs = {k: v for k, v in kwargs.items() if k in accepted}
    kwargs.setdefault("chat_template", getattr(tokenizer, "chat_template", None))
    return cls(image_processor=image_processor, tokenizer=tokenizer, video_processor=None, **kwargs)


def load_processor(source: str, family: str, local_only: bool) -> Any:
    """``AutoProcessor`` where it works, else tokenizer + image processor (module docstring)."""
    from transformers import AutoImageProcessor, AutoProcessor, AutoTokenizer

    try:
        return AutoProcessor.from_pretrained(source, local_files_only=local_only)
    except (ImportError, ValueError, TypeError, AttributeError, OSError) as exc:
        log.info("AutoProcessor failed (%s); assembling tokenizer + image processor", str(exc).splitlines()[0])
    tokenizer = AutoTokenizer.from_pretrained(source, local_files_only=local_only)
    image_processor = AutoImageProcessor.from_pretrained(source, local_files_only=local_only)
    extra: dict[str, Any] = {}
    config_file = Path(source) / "processor_config.json"
    if config_file.exists():
        extra = {k: v for k, v in json.loads(config_file.read_text(encoding="utf-8")).items()
                 if k != "processor_class"}
    return image_only_processor(family, image_processor, tokenizer, **extra)


def load_checkpoint(model: str | Path, *, trust_remote_code: bool = False, allow_download: bool = False,
                    device: str | None = None, dtype: str | None = None) -> LoadedModel:
    """A checkpoint with its processor; ``dtype`` ``auto``/``bfloat16``/``float32`` (default: float32 on the
    CPU, bfloat16 on a GPU)."""
    require_vlm()
    import torch
    from transformers import AutoConfig, AutoModel, AutoModelForImageTextToText, AutoTokenizer

    source, local_only = resolve_source(model, allow_download)
    try:
        config = AutoConfig.from_pretrained(source, local_files_only=local_only, trust_remote_code=trust_remote_code)
    except ValueError as exc:
        if "trust_remote_code" in str(exc):
            raise CheckpointError(f"--model {model}: this checkpoint runs its own code (e.g. the original "
                                  "InternVL2); pass --trust-remote-code to allow that, or use an '-hf' "
                                  "checkpoint") from None
        raise CheckpointError(f"--model {model}: {str(exc).splitlines()[0]}") from None
    family = config.model_type
    device = device or ("cuda" if torch.cuda.is_available() else "cpu")
    if dtype is None:
        torch_dtype = torch.bfloat16 if device.startswith("cuda") else torch.float32
    else:
        torch_dtype = dtype if dtype == "auto" else getattr(torch, dtype)
    if family in REMOTE_CODE_FAMILIES or (trust_remote_code and family not in NATIVE_FAMILIES):
        if not trust_remote_code:
            raise CheckpointError(f"--model {model}: model_type {family} needs --trust-remote-code")
        net = AutoModel.from_pretrained(source, dtype=torch_dtype, trust_remote_code=True,
                                        local_files_only=local_only).to(device)
        tokenizer = AutoTokenizer.from_pretrained(source, trust_remote_code=True, local_files_only=local_only)
        return LoadedModel(net.eval(), None, family, source, remote_code=True, tokenizer=tokenizer)
    if family not in NATIVE_FAMILIES:
        raise CheckpointError(f"--model {model}: model_type {family!r} is not supported; expected one of "
                              f"{', '.join(NATIVE_FAMILIES)} (or --trust-remote-code for internvl_chat)")
    net = AutoModelForImageTextToText.from_pretrained(source, dtype=torch_dtype, local_files_only=local_only)
    processor = load_processor(source, family, local_only)
    return LoadedModel(net.to(device).eval(), processor, family, source, tokenizer=processor.tokenizer)


def save_checkpoint(model: Any, processor: Any, out: str | Path) -> Path:
    """Save weights, config, tokenizer, image processor and chat template so :func:`load_checkpoint` reads
    them back with the native classes."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    model.save_pretrained(out)
    if getattr(processor, "video_processor", None) is not None:
        processor.save_pretrained(out)
        return out
    processor.tokenizer.save_pretrained(out)
    processor.image_processor.save_pretrained(out)
    settings = _processor_settings(processor)
    if settings:
        # The stock processor_config.json layout, read back by load_processor (and by AutoProcessor).
        (out / "processor_config.json").write_text(json.dumps(settings, indent=2) + "\n", encoding="utf-8")
    return out


_COMPONENT_ARGUMENTS = {"self", "image_processor", "tokenizer", "video_processor", "chat_template", "kwargs"}


def _processor_settings(processor: Any) -> dict[str, Any]:
    """The processor's own ``__init__`` settings (e.g. InternVL's ``image_seq_length``) with its stock class
    name; empty when it has none (Qwen2-VL), as the tokenizer and image processor files carry the rest."""
    base = getattr(type(processor), "_stock_class", type(processor))
    names = set(inspect.signature(base.__init__).parameters) - _COMPONENT_ARGUMENTS
    settings = {n: getattr(processor, n) for n in sorted(names)
                if isinstance(getattr(processor, n, None), (bool, int, float, str))}
    return {"processor_class": base.__name__, **settings} if settings else {}
