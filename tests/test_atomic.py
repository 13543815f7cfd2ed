"""Atomic writes: a result file is either complete or absent."""
import json

import numpy as np
import pytest

from sim.core.io import atomic_path, read_json_object, write_json_atomic


def test_json_is_strict_and_complete(tmp_path):
    path = tmp_path / "sub" / "r.json"
    write_json_atomic(path, {"a": float("nan"), "b": [np.float64(1.5), float("inf")], "c": np.int64(3), "p": tmp_path})
    data = json.loads(path.read_text())
    assert data == {"a": None, "b": [1.5, None], "c": 3, "p": str(tmp_path)}
    assert [p.name for p in path.parent.iterdir()] == ["r.json"]  # no temporary left behind


def test_failed_write_keeps_the_old_file_and_leaves_no_temporary(tmp_path):
    path = tmp_path / "r.json"
    path.write_text("old")
    with pytest.raises(TypeError):
        write_json_atomic(path, {"x": object()})
    with pytest.raises(RuntimeError):
        with atomic_path(path) as tmp:
            tmp.write_text("half")
            raise RuntimeError("crash mid-write")
    assert path.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["r.json"]


def test_read_json_object_names_the_file(tmp_path):
    with pytest.raises(FileNotFoundError, match="thing .*none.json not found"):
        read_json_object(tmp_path / "none.json", "thing")
    (tmp_path / "bad.json").write_text("{not json")
    with pytest.raises(ValueError, match="bad.json: not valid JSON"):
        read_json_object(tmp_path / "bad.json", "thing")
    (tmp_path / "list.json").write_text("[1, 2]")
    with pytest.raises(ValueError, match="list.json: expected a JSON object, got list"):
        read_json_object(tmp_path / "list.json", "thing")
    (tmp_path / "ok.json").write_text('{"a": 1}')
    assert read_json_object(tmp_path / "ok.json", "thing") == {"a": 1}
