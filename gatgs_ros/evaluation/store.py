"""The results folder on disk: append-only JSON lines, so a stopped bench resumes.

A record is written as one line and flushed the moment its case is done; a
rerun reads the lines back and skips what is there.  A line cut short by a
crash is ignored on reading and closed with a newline before the next append,
so it never glues onto a good record.  Later lines win over earlier ones with
the same key.

Paths are stored compactly, one string per agent: the start cell as the flat
index ``row * width + col``, a colon, then one letter per move (``u d l r s``, the
actions of :mod:`gatgs_ros.core.grid`), e.g. ``"376:rrdds"``.  Each path is
trimmed after its arrival (:func:`gatgs_ros.core.metrics.trim_paths`) and padded
back on reading.  A 100-agent, 300-step episode takes about 30 kB.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Callable, Dict, Hashable, Iterable, Iterator, List, Sequence

from gatgs_ros.core.grid import Cell, action_between, apply_action
from gatgs_ros.core.metrics import pad_paths, trim_paths

# One letter per action id (UP, DOWN, LEFT, RIGHT, STAY of gatgs_ros.core.grid).
MOVE_LETTERS = "udlrs"


def read_jsonl(path, contains: str = "") -> Iterator[dict]:
    """Yield the JSON objects of ``path``, one a line; skip blank and unreadable lines.

    With ``contains``, lines without that text are skipped unparsed (a cheap
    prefilter for big files, e.g. ``'"gat_gs"'``).
    """
    path = Path(path)
    if not path.is_file():
        return
    with path.open() as fh:
        for line in fh:
            line = line.strip()
            if not line or contains not in line:
                continue
            try:
                obj = json.loads(line)
            except json.JSONDecodeError:
                continue
            if isinstance(obj, dict):
                yield obj


def latest_by(records: Iterable[dict], key: Callable[[dict], Hashable]) -> Dict[Hashable, dict]:
    """Map ``key(record)`` to the last record with that key."""
    out: Dict[Hashable, dict] = {}
    for record in records:
        out[key(record)] = record
    return out


class JsonlWriter:
    """Append records to a JSON lines file, one flushed line each."""

    def __init__(self, path):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        needs_newline = False
        if self.path.is_file() and self.path.stat().st_size:
            with self.path.open("rb") as fh:
                fh.seek(-1, 2)
                needs_newline = fh.read(1) != b"\n"
        self._fh = self.path.open("a")
        if needs_newline:
            self._fh.write("\n")

    def write(self, record: dict) -> None:
        """Append ``record`` as one line and flush it."""
        self._fh.write(json.dumps(record, separators=(",", ":")) + "\n")
        self._fh.flush()

    def close(self) -> None:
        """Close the file."""
        self._fh.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def encode_paths(paths: Sequence[Sequence[Cell]], goals: Sequence[Cell],
                 width: int) -> List[str]:
    """Encode paths as ``"<start index>:<move letters>"``, each trimmed after its arrival."""
    out = []
    for path in trim_paths(paths, goals):
        moves = "".join(MOVE_LETTERS[action_between(a, b)] for a, b in zip(path, path[1:]))
        out.append(f"{int(path[0][0]) * width + int(path[0][1])}:{moves}")
    return out


def decode_paths(encoded: Sequence[str], width: int) -> List[List[Cell]]:
    """Invert :func:`encode_paths`: ``(row, col)`` paths padded to one length."""
    paths = []
    for text in encoded:
        start, _, moves = str(text).partition(":")
        cell = divmod(int(start), width)
        path = [cell]
        for letter in moves:
            cell = apply_action(cell, MOVE_LETTERS.index(letter))
            path.append(cell)
        paths.append(path)
    return pad_paths(paths)


def expert_steps(modes: Sequence[Sequence[str]], num_agents: int,
                 expert: str = "expert") -> List[List[int]]:
    """Per agent, the steps ``t`` whose move (``t -> t + 1``) the expert decided."""
    out: List[List[int]] = [[] for _ in range(num_agents)]
    for t, step in enumerate(modes):
        for agent, mode in enumerate(step):
            if mode == expert:
                out[agent].append(t)
    return out
