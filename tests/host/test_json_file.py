"""host/json_file.py: every reason a user's JSON file is refused, one line naming the file."""

from __future__ import annotations

import pytest

from host.json_file import read_json_file


class BadFile(ValueError):
    pass


@pytest.mark.parametrize("write, reason", [
    (None, "cannot read traffic model"),
    (b"\xff\xfe{}", "is not JSON: not UTF-8 text"),
    (b'{"a": 1,\n "b": }', "is not JSON: line 2: Expecting value"),
    (b"[" * 100_000 + b"]" * 100_000, "is nested too deeply"),
])
def test_refusals_name_the_file_and_the_reason(tmp_path, write, reason):
    p = tmp_path / "m.json"
    if write is not None:
        p.write_bytes(write)
    with pytest.raises(BadFile) as e:
        read_json_file(p, "traffic model", BadFile)
    msg = str(e.value)
    assert reason in msg and str(p) in msg and "\n" not in msg


def test_reads_a_document(tmp_path):
    p = tmp_path / "ok.json"
    p.write_text('{"format": "x", "n": [1, 2.5]}')
    assert read_json_file(p, "calibration", BadFile) == {"format": "x", "n": [1, 2.5]}
