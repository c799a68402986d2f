"""The results folder's JSON lines: compact paths, torn lines, last record wins."""

import json

from gatgs_ros.evaluation.store import (
    JsonlWriter, decode_paths, encode_paths, expert_steps, latest_by, read_jsonl,
)


def test_paths_round_trip_compactly():
    paths = [[(0, 0), (0, 1), (1, 1), (1, 1), (1, 1)],
             [(2, 3), (2, 3), (2, 2), (1, 2), (0, 2)],
             [(3, 3), (3, 3), (3, 3), (3, 3), (3, 3)]]
    goals = [(1, 1), (0, 0), (3, 3)]  # agent 1 does not arrive
    encoded = encode_paths(paths, goals, width=4)
    assert encoded == ["0:rd", "11:sluu", "15:"]
    assert decode_paths(encoded, width=4) == paths


def test_expert_steps_per_agent():
    modes = [["learned", "expert"], ["expert", "expert"], ["learned", "learned"]]
    assert expert_steps(modes, 2) == [[1], [0, 1]]


def test_a_torn_line_is_skipped_and_closed(tmp_path):
    path = tmp_path / "r.jsonl"
    path.write_text(json.dumps({"k": 1}) + "\n" + '{"k": 2, "tor')
    with JsonlWriter(path) as out:
        out.write({"k": 3})
    assert [r["k"] for r in read_jsonl(path)] == [1, 3]
    assert [r["k"] for r in read_jsonl(path, contains='"k":3')] == [3]
    assert list(read_jsonl(tmp_path / "missing.jsonl")) == []


def test_the_last_record_of_a_key_wins():
    records = [{"k": 1, "v": "a"}, {"k": 2, "v": "b"}, {"k": 1, "v": "c"}]
    assert latest_by(records, lambda r: r["k"]) == {1: records[2], 2: records[1]}
