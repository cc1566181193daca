"""Tiny random VLM checkpoints built from configs, for offline tests and smoke runs of the pipeline.

A tiny checkpoint has the real architecture (Qwen2-VL, Qwen2.5-VL or InternVL ``-hf``: vision tower,
merger/projector, language model) at a few hundred thousand parameters, random weights, and an offline
byte-level BPE tokenizer trained on the topology text form with the chat special tokens. It goes through
exactly the code a real checkpoint does (load, train, save, generate, parse); with random weights its answers
are garbage.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

from afsp.perception.vlm.model_io import image_only_processor, require_vlm
from afsp.perception.vlm.prompts import QUESTION
from afsp.scenario.categories import CATEGORIES

TINY_FAMILIES = ("qwen2_vl", "qwen2_5_vl", "internvl")
CHAT_TOKENS = ("<|endoftext|>", "<|im_start|>", "<|im_end|>")
SPECIAL_TOKENS = (*CHAT_TOKENS, "<|vision_start|>", "<|vision_end|>", "<|image_pad|>", "<|video_pad|>")
"""Special tokens of the Qwen2-VL / Qwen2.5-VL tokenizer."""
INTERNVL_IMAGE_TOKENS = {"start_image_token": "<img>", "end_image_token": "</img>",
                         "context_image_token": "<IMG_CONTEXT>", "video_token": "<video>"}
"""The named image tokens InternVL's processor reads off its tokenizer (as in the ``-hf`` checkpoints)."""
GROUNDING_TOKENS = ("<ref>", "</ref>", "<box>", "</box>")
TINY_VOCAB = 800
"""BPE vocabulary size of the tiny tokenizer (before the added tokens)."""
MIN_PIXELS = 28 * 28 * 4
MAX_PIXELS = 28 * 28 * 16
"""Pixel budget of the tiny image processor: at most 16 merged image tokens per frame."""
INTERNVL_TILE = 56
"""Tile side [px] of the tiny InternVL vision tower: 4 × 4 patches of 14 px."""
INTERNVL_TILE_TOKENS = 4
"""Image tokens per tile: (56 / 14)² patches, pixel-shuffled by the downsample ratio 0.5 (16 × 0.25)."""
INTERNVL_MAX_TILES = 4
"""Most tiles a frame is cut into (plus a thumbnail when it is cut at all)."""

CHAT_TEMPLATE = (
    "{% for message in messages %}<|im_start|>{{ message['role'] }}\n"
    "{% if message['content'] is string %}{{ message['content'] }}{% else %}"
    "{% for part in message['content'] %}"
    "{% if part['type'] == 'image' %}<|vision_start|><|image_pad|><|vision_end|>"
    "{% elif part['type'] == 'text' %}{{ part['text'] }}{% endif %}{% endfor %}{% endif %}"
    "<|im_end|>\n{% endfor %}{% if add_generation_prompt %}<|im_start|>assistant\n{% endif %}"
)
"""The Qwen2-VL chat layout (without its default system turn)."""
INTERNVL_CHAT_TEMPLATE = CHAT_TEMPLATE.replace("<|vision_start|><|image_pad|><|vision_end|>", "<IMG_CONTEXT>\n")
"""The InternVL ``-hf`` chat layout: one ``<IMG_CONTEXT>`` per image, which the processor expands to
``<img>`` + the tile tokens + ``</img>`` (without the default system turn)."""


def _corpus() -> list[str]:
    lines = [QUESTION, "user assistant system"]
    for i, category in enumerate(CATEGORIES):
        lines.append(f"<ref>{category}</ref><box>[[{i * 17 % 1000}, {i * 31 % 1000}, {i * 7 % 1000}, "
                     f"{i * 13 % 1000}]]</box> distance: {i * 1.7:.1f} m, orientation: {-i * 2.5:.1f} deg")
    lines.append(" ".join(str(n) for n in range(1001)))
    return lines


def tiny_tokenizer(extra_corpus: Iterable[str] = (), family: str = "qwen2_vl"):  # noqa: ANN201 - transformers
    """An offline byte-level BPE tokenizer with the family's chat/vision special tokens and the grounding tags."""
    from tokenizers import Tokenizer, decoders, models, pre_tokenizers, trainers
    from transformers import PreTrainedTokenizerFast

    tok = Tokenizer(models.BPE())
    tok.pre_tokenizer = pre_tokenizers.ByteLevel(add_prefix_space=False)
    tok.decoder = decoders.ByteLevel()
    internvl = family == "internvl"
    special = [*CHAT_TOKENS, *INTERNVL_IMAGE_TOKENS.values()] if internvl else list(SPECIAL_TOKENS)
    trainer = trainers.BpeTrainer(vocab_size=TINY_VOCAB, special_tokens=special,
                                  initial_alphabet=pre_tokenizers.ByteLevel.alphabet(), show_progress=False)
    tok.train_from_iterator([*_corpus(), *extra_corpus], trainer)
    # InternVL's processor reads its image tokens as named tokenizer attributes (tokenizer.start_image_token).
    named = {"extra_special_tokens": dict(INTERNVL_IMAGE_TOKENS)} if internvl else {}
    fast = PreTrainedTokenizerFast(tokenizer_object=tok, eos_token="<|im_end|>", pad_token="<|endoftext|>", **named)
    fast.add_tokens(list(GROUNDING_TOKENS))  # plain (not special) tokens: they survive skip_special_tokens
    fast.chat_template = INTERNVL_CHAT_TEMPLATE if internvl else CHAT_TEMPLATE
    return fast


def tiny_config(family: str, tokenizer):  # noqa: ANN001, ANN201 - transformers objects
    """A Qwen2-VL / Qwen2.5-VL / InternVL config of a few hundred thousand parameters."""
    ids = {t: tokenizer.convert_tokens_to_ids(t) for t in CHAT_TOKENS}
    text = dict(vocab_size=len(tokenizer), hidden_size=64, intermediate_size=128, num_hidden_layers=2,
                num_attention_heads=4, num_key_value_heads=2, max_position_embeddings=4096,
                bos_token_id=ids["<|endoftext|>"], eos_token_id=ids["<|im_end|>"],
                pad_token_id=ids["<|endoftext|>"])
    if family == "internvl":
        from transformers import InternVLConfig

        # A Qwen2 language model (as in InternVL2.5/3-hf); the projector maps 4 × 32 shuffled channels to 64.
        # Untied head: with tied embeddings two random layers barely move the residual stream, so greedy
        # decoding would only repeat the prompt's last token (a newline) instead of giving varied garbage.
        vision = dict(hidden_size=32, intermediate_size=64, num_hidden_layers=2, num_attention_heads=2,
                      image_size=INTERNVL_TILE, patch_size=14)
        return InternVLConfig(text_config={"model_type": "qwen2", **text, "tie_word_embeddings": False},
                              vision_config=vision, image_token_id=tokenizer.context_image_token_id,
                              image_seq_length=INTERNVL_TILE_TOKENS, downsample_ratio=0.5,
                              tie_word_embeddings=False)
    ids.update({t: tokenizer.convert_tokens_to_ids(t) for t in SPECIAL_TOKENS})
    text["rope_scaling"] = {"type": "mrope", "mrope_section": [2, 3, 3]}  # head_dim 16: 2 + 3 + 3 = 16 / 2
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

    from afsp.perception.vlm.model_io import save_checkpoint

    if family not in TINY_FAMILIES:
        raise ValueError(f"--family: expected one of {', '.join(TINY_FAMILIES)}, got {family!r}")
    tokenizer = tiny_tokenizer(family=family)
    config = tiny_config(family, tokenizer)
    torch.manual_seed(seed)
    model = AutoModelForImageTextToText.from_config(config)
    model.generation_config.eos_token_id = config.text_config.eos_token_id
    model.generation_config.pad_token_id = config.text_config.pad_token_id
    if family == "internvl":
        from transformers.models.got_ocr2.image_processing_pil_got_ocr2 import GotOcr2ImageProcessorPil

        image_processor = GotOcr2ImageProcessorPil(size={"height": INTERNVL_TILE, "width": INTERNVL_TILE},
                                                   crop_to_patches=True, max_patches=INTERNVL_MAX_TILES)
        processor = image_only_processor(family, image_processor, tokenizer,
                                         image_seq_length=INTERNVL_TILE_TOKENS)
    else:
        from transformers.models.qwen2_vl.image_processing_pil_qwen2_vl import Qwen2VLImageProcessorPil

        image_processor = Qwen2VLImageProcessorPil(min_pixels=MIN_PIXELS, max_pixels=MAX_PIXELS)
        processor = image_only_processor(family, image_processor, tokenizer)
    return save_checkpoint(model, processor, out)
