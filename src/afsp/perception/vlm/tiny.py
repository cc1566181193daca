"""Tiny random VLM checkpoints built from configs, for offline tests and smoke runs of the pipeline.

A tiny checkpoint has the real architecture (Qwen2-VL or Qwen2.5-VL: vision tower, merger/projector,
language model) at a few hundred thousand parameters, random weights, and an offline byte-level BPE tokenizer
trained on the topology text form with the chat special tokens. It goes through exactly the code a real
checkpoint does (load, train, save, generate, parse); with random weights its answers are garbage.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

from afsp.perception.vlm.model_io import image_only_processor, require_vlm
from afsp.perception.vlm.prompts import QUESTION
from afsp.scenario.categories import CATEGORIES

TINY_FAMILIES = ("qwen2_vl", "qwen2_5_vl")
SPECIAL_TOKENS = ("<|endoftext|>", "<|im_start|>", "<|im_end|>", "<|vision_start|>", "<|vision_end|>",
                  "<|image_pad|>", "<|video_pad|>")
GROUNDING_TOKENS = ("<ref>", "</ref>", "<box>", "</box>")
TINY_VOCAB = 800
"""BPE vocabulary size of the tiny tokenizer (before the added tokens)."""
MIN_PIXELS = 28 * 28 * 4
MAX_PIXELS = 28 * 28 * 16
"""Pixel budget of the tiny image processor: at most 16 merged image tokens per frame."""

CHAT_TEMPLATE = (
    "{% for message in messages %}<|im_start|>{{ message['role'] }}\n"
    "{% if message['content'] is string %}{{ message['content'] }}{% else %}"
    "{% for part in message['content'] %}"
    "{% if part['type'] == 'image' %}<|vision_start|><|image_pad|><|vision_end|>"
    "{% elif part['type'] == 'text' %}{{ part['text'] }}{% endif %}{% endfor %}{% endif %}"
    "<|im_end|>\n{% endfor %}{% if add_generation_prompt %}<|im_start|>assistant\n{% endif %}"
)
"""The Qwen2-VL chat layout (without its default system turn)."""


def _corpus() -> list[str]:
    lines = [QUESTION, "user assistant system"]
    for i, category in enumerate(CATEGORIES):
        lines.append(f"<ref>{category}</ref><box>[[{i * 17 % 1000}, {i * 31 % 1000}, {i * 7 % 1000}, "
                     f"{i * 13 % 1000}]]</box> distance: {i * 1.7:.1f} m, orientation: {-i * 2.5:.1f} deg")
    lines.append(" ".join(str(n) for n in range(1001)))
    return lines


def tiny_tokenizer(extra_corpus: Iterable[str] = ()):  # noqa: ANN201 - a transformers fast tokenizer
    """An offline byte-level BPE tokenizer with the Qwen chat/vision special tokens and the grounding tags."""
    from tokenizers import Tokenizer, decoders, models, pre_tokenizers, trainers
    from transformers import PreTrainedTokenizerFast

    tok = Tokenizer(models.BPE())
    tok.pre_tokenizer = pre_tokenizers.ByteLevel(add_prefix_space=False)
    tok.decoder = decoders.ByteLevel()
    trainer = trainers.BpeTrainer(vocab_size=TINY_VOCAB, special_tokens=list(SPECIAL_TOKENS),
                                  initial_alphabet=pre_tokenizers.ByteLevel.alphabet(), show_progress=False)
    tok.train_from_iterator([*_corpus(), *extra_corpus], trainer)
    fast = PreTrainedTokenizerFast(tokenizer_object=tok, eos_token="<|im_end|>", pad_token="<|endoftext|>")
    fast.add_tokens(list(GROUNDING_TOKENS))  # plain (not special) tokens: they survive skip_special_tokens
    fast.chat_template = CHAT_TEMPLATE
    return fast


def tiny_config(family: str, tokenizer):  # noqa: ANN001, ANN201 - transformers objects
    """A Qwen2-VL / Qwen2.5-VL config of a few hundred thousand parameters."""
    ids = {t: tokenizer.convert_tokens_to_ids(t) for t in SPECIAL_TOKENS}
    text = dict(vocab_size=len(tokenizer), hidden_size=64, intermediate_size=128, num_hidden_layers=2,
                num_attention_heads=4, num_key_value_heads=2, max_position_embeddings=4096,
                rope_scaling={"type": "mrope", "mrope_section": [2, 3, 3]},  # head_dim 16: 2 + 3 + 3 = 16 / 2
                bos_token_id=ids["<|endoftext|>"], eos_token_id=ids["<|im_end|>"],
                pad_token_id=ids["<|endoftext|>"])
    tokens = dict(image_token_id=ids["<|image_pad|>"], video_token_id=ids["<|video_pad|>"],
                  vision_start_token_id=ids["<|vision_start|>"], vision_end_token_id=ids["<|vision_end|>"])
    if family == "qwen2_vl":
        from transformers import Qwen2VLConfig
        return Qwen2VLConfig(text_config=text, vision_config=dict(depth=2, embed_dim=32, hidden_size=64,
                                                                  num_heads=2, mlp_ratio=2), **tokens)
    if family == "qwen2_5_vl":
        from transformers import Qwen2_5_VLConfig
        vision = dict(depth=2, hidden_size=32, intermediate_size=64, num_heads=2, out_hidden_size=64,
                      fullatt_block_indexes=[1], window_size=56)
        return Qwen2_5_VLConfig(text_config=text, vision_config=vision, **tokens)
    raise ValueError(f"--family: expected one of {', '.join(TINY_FAMILIES)}, got {family!r}")


def build_tiny_checkpoint(out: str | Path, family: str = "qwen2_vl", seed: int = 0) -> Path:
    """Write a tiny random checkpoint (weights, config, tokenizer, image processor, chat template) to ``out``."""
    require_vlm()
    import torch
    from transformers import AutoModelForImageTextToText
    from transformers.models.qwen2_vl.image_processing_pil_qwen2_vl import Qwen2VLImageProcessorPil

    from afsp.perception.vlm.model_io import save_checkpoint

    if family not in TINY_FAMILIES:
        raise ValueError(f"--family: expected one of {', '.join(TINY_FAMILIES)}, got {family!r}")
    tokenizer = tiny_tokenizer()
    config = tiny_config(family, tokenizer)
    torch.manual_seed(seed)
    model = AutoModelForImageTextToText.from_config(config)
    model.generation_config.eos_token_id = config.text_config.eos_token_id
    model.generation_config.pad_token_id = config.text_config.pad_token_id
    image_processor = Qwen2VLImageProcessorPil(min_pixels=MIN_PIXELS, max_pixels=MAX_PIXELS)
    processor = image_only_processor(family, image_processor, tokenizer)
    return save_checkpoint(model, processor, out)
