"""Input documents: every reader refuses what it cannot read whole, in one line."""

import os

import pytest

from maryland_mj import documents
from maryland_mj.documents import read_document, read_value


def test_a_fifo_a_device_and_a_folder_are_refused_before_reading(tmp_path):
    fifo = tmp_path / "pipe.json"
    os.mkfifo(fifo)  # reading it would hang until a writer came
    with pytest.raises(ValueError, match=r"pipe\.json: it is not a regular file"):
        read_document(fifo, "params file")
    with pytest.raises(ValueError, match="/dev/zero: it is not a regular file"):
        read_document("/dev/zero", "params file")  # would read until memory ran out
    with pytest.raises(ValueError, match="it is a folder"):
        read_document(tmp_path, "params file")


@pytest.mark.parametrize(
    ("name", "text"),
    [
        ("deep.json", "[" * 100_000 + "]" * 100_000),
        ("deep.toml", "a = " + "[" * 100_000 + "]" * 100_000),
        ("deeper.json", '{"a": ' + "[" * 80 + "]" * 80 + "}"),  # parses, still too deep
    ],
)
def test_deep_nesting_is_one_line_not_a_recursion_error(tmp_path, name, text):
    path = tmp_path / name
    path.write_text(text)
    with pytest.raises(ValueError, match=f"nested deeper than {documents.MAX_DEPTH} levels"):
        read_value(path, "sweep file")


def test_an_oversize_document_is_refused_by_its_size(tmp_path, monkeypatch):
    monkeypatch.setattr(documents, "MAX_BYTES", 100)
    path = tmp_path / "big.json"
    path.write_text('{"a": "' + "x" * 200 + '"}')
    with pytest.raises(ValueError, match="more than the 0 MiB"):
        read_document(path, "score file")


def test_the_cli_refuses_such_files_with_exit_2(tmp_path, capsys, bad_input):
    out = tmp_path / "out"
    argv = ["compare", "--controllers", "pid", "--duration", "0.1", "--out", str(out)]
    bad_input(capsys, [*argv, "--params", "/dev/zero"], "not a regular file", out)
    deep = tmp_path / "deep.json"
    deep.write_text("[" * 100_000 + "]" * 100_000)
    bad_input(capsys, [*argv, "--disturbance", str(deep)], "nested deeper than", out)
    bad_input(
        capsys,
        [*argv, "--noise", "1"],
        "--noise takes JSON text ({...} or [...]) or a .json/.toml file, got '1'",
        out,
    )
