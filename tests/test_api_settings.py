"""Service settings from the environment, and API keys (no server needed)."""

from __future__ import annotations

import pytest

from raypath.api.auth import Keys, KeysError, read_keys_file
from raypath.api.jobs import public_message
from raypath.api.settings import Settings, SettingsError


def test_settings_from_env(monkeypatch, tmp_path):
    monkeypatch.setenv("RAYPATH_JOB_WALL_S", "12.5")
    monkeypatch.setenv("RAYPATH_JOB_MEMORY_BYTES", "2e9")
    monkeypatch.setenv("RAYPATH_MAX_QUEUE", "3")
    s = Settings.from_env(tmp_path, workers=2)
    assert (s.job_wall_s, s.job_memory_bytes, s.max_queue, s.workers) == (12.5, 2_000_000_000, 3, 2)
    assert s.queue_per_key == 3
    for bad in ("abc", "-1", "inf", "nan"):
        monkeypatch.setenv("RAYPATH_JOB_WALL_S", bad)
        with pytest.raises(SettingsError, match="RAYPATH_JOB_WALL_S"):
            Settings.from_env(tmp_path)


def test_keys(tmp_path):
    path = tmp_path / "keys"
    path.write_text("# comment\n\nalice 0123456789abcdef\nbob fedcba9876543210\n")
    assert read_keys_file(path) == {"alice": "0123456789abcdef", "bob": "fedcba9876543210"}
    keys = Keys(keys_file=path)
    assert keys.owner("0123456789abcdef") == "alice" and keys.owner("fedcba9876543210") == "bob"
    assert keys.owner("0123456789abcdeX") is None and keys.owner(None) is None
    assert Keys().owner(None) == "" and Keys("k").owner("k") == "default"
    for text, words in (("alice short\n", "shorter"), ("a b c\n", "NAME KEY"), ("", "no keys"),
                        ("a 0123456789abcdef\na 0123456789abcdeg\n", "twice")):
        path.write_text(text)
        with pytest.raises(KeysError, match=words) as err:
            read_keys_file(path)
        assert "0123456789abcde" not in str(err.value)  # keys are never echoed


def test_public_messages_hide_server_paths():
    text = "cannot read /srv/raypath-data/scenes/abc.ply: bad header; see /usr/lib/x/y.so"
    out = public_message(text, "/srv/raypath-data")
    assert "/srv" not in out and "/usr" not in out and "abc.ply" in out and "y.so" in out
    assert public_message("1/2 of the cells") == "1/2 of the cells"
