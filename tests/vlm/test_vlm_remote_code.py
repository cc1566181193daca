"""The remote-code path (the original InternVL2 checkpoints) against a local stand-in checkpoint whose own code
has InternVL2's documented ``chat(tokenizer, pixel_values, question, generation_config)`` API: refused without
``--trust-remote-code``, loaded with it, fed one normalised 448 × 448 tile, and its answer parsed leniently.
The real InternVL2 code is not exercised (it is downloaded with its weights)."""

import json
import os

import pytest

os.environ["HF_HUB_OFFLINE"] = "1"
torch = pytest.importorskip("torch")
pytest.importorskip("transformers")
safetensors_torch = pytest.importorskip("safetensors.torch")

from PIL import Image  # noqa: E402

from afsp.perception.vlm.inference import REMOTE_IMAGE_SIZE, VlmDetector  # noqa: E402
from afsp.perception.vlm.model_io import CheckpointError, load_checkpoint  # noqa: E402
from afsp.perception.vlm.prompts import QUESTION  # noqa: E402
from afsp.perception.vlm.tiny import tiny_tokenizer  # noqa: E402

ANSWER = ("<ref>vehicle</ref><box>[[448, 456, 552, 545]]</box> distance: 22.0 m, orientation: 0.0 deg\n"
          "this line is not a topology node")

CONFIGURATION = '''
from transformers import PretrainedConfig


class StandInConfig(PretrainedConfig):
    model_type = "internvl_chat"
'''

MODELING = f'''
import torch
from transformers import PreTrainedModel

from .configuration_standin import StandInConfig


class StandInChatModel(PreTrainedModel):
    config_class = StandInConfig

    def __init__(self, config):
        super().__init__(config)
        self.proj = torch.nn.Linear(3, 1)
        self.calls = []
        self.post_init()

    def chat(self, tokenizer, pixel_values, question, generation_config, history=None, return_history=False):
        self.calls.append((tuple(pixel_values.shape), pixel_values.dtype, float(pixel_values.mean()),
                           question, dict(generation_config)))
        return {ANSWER!r}
'''


@pytest.fixture(scope="module")
def standin(tmp_path_factory):
    root = tmp_path_factory.mktemp("remote_code") / "internvl2-standin"
    root.mkdir()
    (root / "configuration_standin.py").write_text(CONFIGURATION)
    (root / "modeling_standin.py").write_text(MODELING)
    (root / "config.json").write_text(json.dumps({
        "model_type": "internvl_chat", "architectures": ["StandInChatModel"],
        "auto_map": {"AutoConfig": "configuration_standin.StandInConfig",
                     "AutoModel": "modeling_standin.StandInChatModel"}}))
    safetensors_torch.save_file({"proj.weight": torch.zeros(1, 3), "proj.bias": torch.zeros(1)},
                                str(root / "model.safetensors"))
    tiny_tokenizer().save_pretrained(root)
    return root


def test_a_remote_code_checkpoint_is_refused_without_the_flag(standin):
    with pytest.raises(CheckpointError, match="--trust-remote-code"):
        load_checkpoint(standin)


def test_with_the_flag_the_chat_api_reads_one_normalised_tile_and_its_answer_is_parsed(standin):
    loaded = load_checkpoint(standin, trust_remote_code=True, device="cpu")
    assert loaded.remote_code and loaded.processor is None and loaded.tokenizer is not None
    detector = VlmDetector(loaded, max_new_tokens=64)
    white = Image.new("RGB", (800, 600), (255, 255, 255))
    detection = detector.detect_image(white)
    assert [n.category for n in detection.graph.nodes] == ["vehicle"]
    assert len(detection.parse_errors) == 1 and detector.parse_errors == 1
    shape, dtype, mean, question, generation = loaded.model.calls[-1]
    assert shape == (1, 3, REMOTE_IMAGE_SIZE, REMOTE_IMAGE_SIZE) and dtype == torch.float32
    # White after ImageNet normalisation: mean over channels of (1 - mean_c) / std_c.
    expected = sum((1 - m) / s for m, s in zip((0.485, 0.456, 0.406), (0.229, 0.224, 0.225), strict=True)) / 3
    assert mean == pytest.approx(expected, rel=1e-4)
    assert question == "<image>\n" + QUESTION
    assert generation == {"max_new_tokens": 64, "do_sample": False}


def test_a_remote_code_checkpoint_cannot_be_fine_tuned(standin, tmp_path):
    from afsp.perception.vlm.dataset import DatasetOptions, build_dataset
    from afsp.perception.vlm.train import TrainConfig, train

    build_dataset(tmp_path / "data", DatasetOptions(frames=2, seed=1, test_fraction=0.0, width=112, height=84))
    with pytest.raises(CheckpointError, match="inference-only"):
        train(standin, tmp_path / "data", tmp_path / "out", TrainConfig(epochs=1, max_steps=1, device="cpu"),
              trust_remote_code=True)
