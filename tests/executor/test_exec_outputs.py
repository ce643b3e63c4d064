"""executor/sim/outputs.py: exact CSV header and formatting, torn-line tolerant readers, atomic
summary."""

from __future__ import annotations

import json

import numpy as np
import pytest

from executor.sim.outputs import (
    TRAJECTORY_HEADER,
    EventWriter,
    TrajectoryWriter,
    read_events,
    read_trajectory,
    write_summary,
)


def test_trajectory_format_is_fixed(tmp_path):
    w = TrajectoryWriter(tmp_path / "t.csv")
    p = np.array([[1.23456, -0.00001], [2.0, 3.0]])
    v = np.array([[0.5, 0.25], [0.0, -1.0]])
    w.write_step(0.05, [1, 2], ["vehicle", "vehicle"], p, v, np.array([0.559, 1.0]),
                 np.array([0.4636, -1.5708]), np.array([0.01, 0.0]), ["nrv", "rv"],
                 np.array([0.5, np.nan]))
    w.write_step(0.1, [1], ["vehicle"], p[:1], v[:1], np.array([0.559]), np.array([0.4636]),
                 np.array([0.01]), ["nrv"])
    w.close()
    lines = (tmp_path / "t.csv").read_text().splitlines()
    # docs/formats.md header, exactly
    assert lines[0] == TRAJECTORY_HEADER
    assert TRAJECTORY_HEADER == "t,id,kind,x,y,vx,vy,speed,heading,formation_error,role,yaw"
    assert lines[1] == "0.050,1,vehicle,1.2346,0.0000,0.5000,0.2500,0.5590,0.4636,0.0100,nrv,0.5000"
    assert lines[2] == "0.050,2,vehicle,2.0000,3.0000,0.0000,-1.0000,1.0000,-1.5708,0.0000,rv,nan"
    # without a yaw (point vehicles, UOs): the yaw is the course
    assert lines[3] == "0.100,1,vehicle,1.2346,0.0000,0.5000,0.2500,0.5590,0.4636,0.0100,nrv,0.4636"


def test_readers_ignore_a_torn_last_line(tmp_path):
    f = tmp_path / "t.csv"
    f.write_text(TRAJECTORY_HEADER + "\n0.000,1,vehicle,0,0,0,0,0,0,0,rv,0\n0.050,1,vehicle,0,0,"
                 "0,0,0,0,0,rv,")
    tr = read_trajectory(f)
    assert tr["t"].tolist() == [0.0] and tr["role"].tolist() == ["rv"]
    e = tmp_path / "e.jsonl"
    ew = EventWriter(e)
    ew.write(1.0, "formation_switch", **{"from": "reference", "to": "b"})
    ew.close()
    with open(e, "a") as fh:
        fh.write('{"t": 2.0, "ty')
    assert read_events(e) == [{"t": 1.0, "type": "formation_switch", "from": "reference", "to": "b"}]


def test_summary_is_replaced_atomically(tmp_path):
    f = tmp_path / "summary.json"
    write_summary(f, {"completed": False, "x": float("inf"), "n": np.int64(3)})
    assert json.loads(f.read_text()) == {"completed": False, "x": None, "n": 3}
    write_summary(f, {"completed": True})
    assert json.loads(f.read_text()) == {"completed": True}
    assert not list(tmp_path.glob("*.tmp"))


def test_batched_rows_are_the_same_bytes_as_single_steps(tmp_path):
    # write_rows (the runtime's batched log) == write_step per step, incl. -0.0000 fields
    rng = np.random.default_rng(2)
    B, ids, kinds, roles = 7, [4, 1, 9], ["vehicle"] * 3, ["nrv", "rv", "nrv"]
    rows = rng.normal(0, 3, (B, 3, 9))
    rows[..., 0] = 0.05 * np.arange(B)[:, None] + 1e-12
    rows[2, 1, 3] = -0.00001
    a, b = TrajectoryWriter(tmp_path / "a.csv"), TrajectoryWriter(tmp_path / "b.csv")
    a.write_rows(ids, kinds, rows, roles)
    for r in rows:
        b.write_step(r[0, 0], ids, kinds, r[:, 1:3], r[:, 3:5], r[:, 5], r[:, 6], r[:, 7], roles,
                     r[:, 8])
    a.close()
    b.close()
    text = (tmp_path / "a.csv").read_text()
    assert text == (tmp_path / "b.csv").read_text() and a.rows == b.rows == 3 * B
    assert "-0.0000," not in text and text.splitlines()[1 + 2 * 3 + 1].split(",")[5] == "0.0000"


def test_background_summary_rewrites_are_ordered_and_complete(tmp_path):
    from executor.sim.outputs import SummaryRewriter

    f = tmp_path / "summary.json"
    w = SummaryRewriter()
    for k in range(30):
        w.write(f, {"completed": False, "k": k})
    w.close()
    assert json.loads(f.read_text()) == {"completed": False, "k": 29}
    assert not list(tmp_path.glob("*.tmp"))
    w = SummaryRewriter()
    w.write(tmp_path / "missing" / "summary.json", {"k": 0})   # no such directory
    with pytest.raises(FileNotFoundError):                    # the worker's error surfaces
        w.close()
