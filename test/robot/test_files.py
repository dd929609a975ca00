"""files.JsonLinesLog on a full disk (/dev/full answers every write with ENOSPC): the log ends with
one line saying so, the process that logs goes on."""
import os

import pytest

from cube_sorter_robot.files import JsonLinesLog, read_json_lines


@pytest.mark.skipif(not os.path.exists("/dev/full"), reason="needs /dev/full")
def test_a_full_disk_ends_the_log_with_one_warning_and_no_exception():
    warned = []
    log = JsonLinesLog("/dev/full", warn=warned.append)
    assert log.write({"a": 1}) is False
    assert log.write({"a": 2}) is False           # nothing more tried, nothing more said
    log.close()
    assert len(warned) == 1 and "/dev/full: not written from line 1 on" in warned[0] and log.error == warned[0]


def test_lines_are_written_and_read_back(tmp_path):
    log = JsonLinesLog(tmp_path / "sub" / "log.jsonl")
    assert log.write({"a": 1}) and log.write({"b": [1, 2]})
    log.close()
    assert read_json_lines(tmp_path / "sub" / "log.jsonl") == [{"a": 1}, {"b": [1, 2]}] and log.lines == 2
