"""Run manifest: content hashes, stage keys, done/started bookkeeping, bad manifests."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

from nerftwin.errors import InputError
from nerftwin.io.digest import file_sha256
from nerftwin.pipeline.manifest import MANIFEST_NAME, Manifest, inputs_digest, stage_key


def test_file_digest_is_sha256_of_content(tmp_path: Path) -> None:
    import hashlib

    path = tmp_path / "a.bin"
    path.write_bytes(b"nerftwin" * 1000)
    assert file_sha256(path) == hashlib.sha256(b"nerftwin" * 1000).hexdigest()


def test_inputs_digest_follows_content_not_time(tmp_path: Path) -> None:
    folder = tmp_path / "images"
    folder.mkdir()
    (folder / "a.png").write_bytes(b"1")
    (folder / "b.png").write_bytes(b"2")
    before = inputs_digest([folder], tmp_path)
    os.utime(folder / "a.png", (1, 1))
    assert inputs_digest([folder], tmp_path) == before  # touching a file changes nothing
    (folder / "a.png").write_bytes(b"3")
    assert inputs_digest([folder], tmp_path) != before
    (folder / "a.png").write_bytes(b"1")
    assert inputs_digest([folder], tmp_path) == before
    (folder / "c.png").write_bytes(b"")
    assert inputs_digest([folder], tmp_path) != before  # a new file, even empty, counts


def test_missing_input_differs_from_empty_file(tmp_path: Path) -> None:
    missing = inputs_digest([tmp_path / "video.mp4"], tmp_path)
    (tmp_path / "video.mp4").write_bytes(b"")
    assert inputs_digest([tmp_path / "video.mp4"], tmp_path) != missing


def test_stage_key_depends_on_options_and_order_free_dicts() -> None:
    assert stage_key("x", {"a": 1, "b": 2}) == stage_key("x", {"b": 2, "a": 1})
    assert stage_key("x", {"a": 1}) != stage_key("x", {"a": 2})
    assert stage_key("x", {"a": 1}) != stage_key("y", {"a": 1})


def test_done_needs_same_key_and_outputs(tmp_path: Path) -> None:
    manifest = Manifest.load(tmp_path)
    manifest.mark_started("cloud", "k1")
    assert not manifest.is_done("cloud", "k1", tmp_path)
    assert manifest.started_key("cloud") == "k1"
    (tmp_path / "cloud.ply").write_bytes(b"ply")
    manifest.mark_done("cloud", "k1", ["cloud.ply"], 1.0, {"n_points": 3})
    reread = Manifest.load(tmp_path)
    assert reread.is_done("cloud", "k1", tmp_path)
    assert not reread.is_done("cloud", "k2", tmp_path)
    (tmp_path / "cloud.ply").unlink()
    assert not reread.is_done("cloud", "k1", tmp_path)  # an output deleted by hand: run it again
    reread.forget(["cloud"])
    assert Manifest.load(tmp_path).started_key("cloud") is None


def test_failed_stage_is_not_done(tmp_path: Path) -> None:
    manifest = Manifest.load(tmp_path)
    manifest.mark_failed("poses", "k", "too few frames registered")
    assert not manifest.is_done("poses", "k", tmp_path)
    data = json.loads((tmp_path / MANIFEST_NAME).read_text())
    assert data["stages"]["poses"]["error"] == "too few frames registered"


@pytest.mark.parametrize("text", ["{not json", json.dumps({"stages": {}}), json.dumps([1, 2])])
def test_bad_manifest_says_how_to_recover(tmp_path: Path, text: str) -> None:
    (tmp_path / MANIFEST_NAME).write_text(text)
    with pytest.raises(InputError, match="delete it"):
        Manifest.load(tmp_path)
