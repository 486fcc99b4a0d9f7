"""Keys from PHM_API_KEYS_FILE rotate without a restart (docs/security.md, "Key rotation")."""

from __future__ import annotations

import os

import pytest
from fastapi.testclient import TestClient

from app.config import parse_keys
from tests.helpers import clear_caches


def _write(path, text: str, bump: int) -> None:
    path.write_text(text, encoding="utf-8")
    st = path.stat()
    os.utime(path, ns=(st.st_atime_ns, st.st_mtime_ns + bump * 1_000_000_000))  # a distinct mtime


def test_a_key_file_is_read_again_when_it_changes(database_url, tmp_path, monkeypatch):
    keys = tmp_path / "keys"
    _write(keys, "# plant keys\nacme:old-key\n", 1)
    monkeypatch.setenv("PHM_API_KEYS", "zeta:z-key")
    monkeypatch.setenv("PHM_API_KEYS_FILE", str(keys))
    clear_caches()
    from app.main import create_app

    def status(key: str) -> int:
        return client.get("/v1/assets", headers={"X-API-Key": key}).status_code

    with TestClient(create_app()) as client:
        assert (status("old-key"), status("new-key"), status("z-key")) == (200, 401, 200)
        _write(keys, "acme:old-key, acme:new-key\n", 2)  # rotation: both for a while
        assert (status("old-key"), status("new-key")) == (200, 200)
        _write(keys, "acme:new-key\n", 3)
        assert (status("old-key"), status("new-key")) == (401, 200)
        keys.unlink()  # an unreadable file keeps the keys last read
        assert status("new-key") == 200
    clear_caches()


def test_key_lines_are_parsed_strictly():
    assert parse_keys("a:1, b:2\n# c:3\n\nd:4 # note", "X") == {"1": "a", "2": "b", "4": "d"}
    with pytest.raises(ValueError, match="not of the form"):
        parse_keys("acme-without-key", "X")
