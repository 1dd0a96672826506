"""The test encoder (pixels → colour classes) and the OpenCLIP adapter's local-weights loading."""

import numpy as np
import pytest

from nerftwin.errors import InputError
from nerftwin.semantic.encoders import WEIGHTS_ENV, build_encoder, read_state_dict, unit_rows, weights_path
from nerftwin.synthetic import build_scene
from nerftwin.synthetic.encoder import SyntheticColourEncoder


def _colour(scene, category):
    return next(np.array(o.colour) for o in scene.objects if o.category == category)


def test_test_encoder_histogram_from_pixels():
    enc = SyntheticColourEncoder()
    room = build_scene("room")
    wall, chair = _colour(room, "wall"), _colour(room, "chair")
    crop = np.zeros((1, 4, 4, 3))
    crop[0, :, :3] = wall * 0.7  # 12 shaded wall pixels
    crop[0, :, 3] = chair * 0.9  # 4 chair pixels
    emb = enc.encode_images(crop)[0]
    expected = np.zeros(enc.dim)
    expected[enc.classes.index("wall")], expected[enc.classes.index("chair")] = 12, 4
    np.testing.assert_allclose(emb, expected / np.linalg.norm(expected), atol=1e-6)
    # shading and the black background
    assert enc.pixel_classes(np.array([wall * 0.55, chair * 1.0, [0.01, 0.01, 0.01]])).tolist() == [
        enc.classes.index("wall"),
        enc.classes.index("chair"),
        enc.classes.index("dark"),
    ]
    with pytest.raises(InputError):
        enc.encode_images(np.zeros((4, 4, 3)))


def test_test_encoder_phrases():
    enc = SyntheticColourEncoder()
    e = enc.encode_text(["chair", "Desk", "table", "furniture", "object", "things", "wall"])
    assert e[0] @ e[1] == pytest.approx(0.0) and e[1] @ e[2] == pytest.approx(1.0)  # desk names the table class
    assert e[3] @ e[0] == pytest.approx(0.5)  # furniture: mean of four classes
    assert abs(e[4] @ e[0]) < 1e-6 and abs(e[4] @ e[5]) < 0.99  # canonical phrases: orthogonal to classes, distinct
    np.testing.assert_allclose(np.linalg.norm(e, axis=1), 1.0, atol=1e-6)
    np.testing.assert_array_equal(enc.encode_text(["object"]), enc.encode_text(["object"]))  # deterministic
    assert enc.identity() == SyntheticColourEncoder().identity()


def test_missing_weights_say_where_to_get_them(tmp_path, monkeypatch):
    monkeypatch.delenv(WEIGHTS_ENV, raising=False)
    with pytest.raises(InputError, match="huggingface.co/laion/CLIP-ViT-B-16-laion2B-s34B-b88K"):
        build_encoder("openclip")
    with pytest.raises(InputError, match="does not exist"):
        weights_path(tmp_path / "nope.bin")
    monkeypatch.setenv(WEIGHTS_ENV, str(tmp_path / "nope.bin"))
    with pytest.raises(InputError, match="nope.bin does not exist"):
        build_encoder("openclip")
    with pytest.raises(InputError, match="unknown encoder"):
        build_encoder("clipper")


def test_state_dict_reading(tmp_path):
    import torch

    path = tmp_path / "w.pt"
    torch.save({"state_dict": {"module.a": torch.ones(2), "module.b": torch.zeros(1)}}, path)
    assert sorted(read_state_dict(path)) == ["a", "b"]
    bad = tmp_path / "bad.bin"
    bad.write_bytes(b"not a checkpoint")
    with pytest.raises(InputError, match="not a readable"):
        read_state_dict(bad)
    torch.save({"x": 1}, path)
    with pytest.raises(InputError, match="no OpenCLIP state dict"):
        read_state_dict(path)


TINY = {
    "embed_dim": 16,
    "vision_cfg": {"image_size": 32, "layers": 1, "width": 32, "patch_size": 16, "head_width": 16},
    "text_cfg": {"context_length": 77, "vocab_size": 49408, "width": 32, "heads": 2, "layers": 1},
}


def test_openclip_adapter_loads_saved_random_weights(tmp_path, monkeypatch):
    try:
        import open_clip
    except Exception as exc:  # not installed, or a torchvision that does not match torch
        pytest.skip(f"open_clip_torch (optional extra 'language') is not importable: {type(exc).__name__}: {exc}")
    import json

    import torch

    (tmp_path / "cfg").mkdir()
    (tmp_path / "cfg" / "nerftwin-tiny.json").write_text(json.dumps(TINY))
    open_clip.add_model_config(tmp_path / "cfg")
    torch.manual_seed(0)
    reference = open_clip.create_model("nerftwin-tiny", pretrained=None).eval()
    weights = tmp_path / "tiny.pt"
    torch.save(reference.state_dict(), weights)
    monkeypatch.setenv(WEIGHTS_ENV, str(weights))
    enc = build_encoder("openclip", arch="nerftwin-tiny")
    assert enc.dim == 16 and enc.identity().startswith("openclip:nerftwin-tiny:")
    crops = np.random.default_rng(0).uniform(size=(3, 20, 20, 3)).astype(np.float32)
    emb = enc.encode_images(crops)
    assert emb.shape == (3, 16)
    np.testing.assert_allclose(np.linalg.norm(emb, axis=1), 1.0, atol=1e-5)
    # the same numbers as the saved model run by hand (resize, CLIP normalisation, unit length)
    x = torch.nn.functional.interpolate(
        torch.from_numpy(crops).permute(0, 3, 1, 2), size=(32, 32), mode="bicubic", align_corners=False
    ).clamp(0, 1)
    mean = torch.tensor(open_clip.OPENAI_DATASET_MEAN).view(1, 3, 1, 1)
    std = torch.tensor(open_clip.OPENAI_DATASET_STD).view(1, 3, 1, 1)
    with torch.no_grad():
        expected = unit_rows(reference.encode_image((x - mean) / std).numpy())
        text = unit_rows(reference.encode_text(open_clip.get_tokenizer("nerftwin-tiny")(["wall", "chair"])).numpy())
    np.testing.assert_allclose(emb, expected, atol=1e-5)
    np.testing.assert_allclose(enc.encode_text(["wall", "chair"]), text, atol=1e-5)
    # weights of another architecture are refused with a clear message
    torch.save({"visual.proj": torch.zeros(3)}, weights)
    with pytest.raises(InputError, match="does not fit OpenCLIP nerftwin-tiny"):
        build_encoder("openclip", weights, arch="nerftwin-tiny")
