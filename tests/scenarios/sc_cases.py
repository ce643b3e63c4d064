"""What every scenario run of the suite is expected to show: its intruders and the stated
restoration bound. Data only; the assertions are in the test_sc_*.py modules.

Restoration bounds [s after the intruder's last topology_remove / alert_exit / fault end]:
max(8 s, 1.5 x the value measured on 2026-12-13, rounded up). The measured values follow
the certified topology's slowest closed-loop mode: leader-follower (-0.66 1/s) needs
ln(1.5 m / 0.1 m) / 0.66 = 4.1 s to bring an alert-radius displacement below 0.1 m (3-5.6 s
measured, so 8 s = 2x that); the Fig. 6 triangle (-0.096 1/s) 19 s, the joined 4-vehicle
graph of leave_join (-0.155 1/s) 10.4 s. The 1.5x margin absorbs controller tuning changes
that keep these eigenvalues.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Case:
    """intruders : ids whose reactions must be added and removed (UOs, runaway / broken
    vehicles); reacted : the subset that must cause a topology_add + topology_remove;
    restore_s : stated restoration bound [s]; measured_s : value measured when stated."""

    intruders: tuple[int, ...]
    reacted: tuple[int, ...]
    restore_s: float
    measured_s: float


CASES: dict[str, Case] = {
    # Fig. 5 A (paper mode): 1 already reacts to 4 -> alert entry, no topology change (Table I)
    "fig5a_runaway": Case((4,), (), 8.0, 4.5),
    "fig5b_runaway": Case((4,), (4,), 8.0, 4.0),
    "fig5c_runaway": Case((4,), (4,), 9.0, 5.6),
    # predictive mode on the same files: 4 is predicted; in A it never comes near 1's area
    "fig5a_runaway@predictive": Case((4,), (), 8.0, 4.7),
    "fig5b_runaway@predictive": Case((4,), (4,), 8.0, 5.2),
    "fig5c_runaway@predictive": Case((4,), (4,), 8.0, 4.8),
    "fig6_uo_pass": Case((4,), (4,), 30.0, 19.0),
    "uo_head_on": Case((101,), (101,), 8.0, 4.8),
    "uo_crossing": Case((101,), (101,), 8.0, 3.1),
    # the same crossing in a cross current with wind, gusts, a lossy delayed radio and
    # drifting debris (102): the steady disturbance error slows the last few cm
    "uo_crossing_disturbed": Case((101, 102), (101, 102), 18.0, 11.6),
    "six_uos": Case((201, 202, 203, 204, 205, 206), (201, 202, 203, 204, 205, 206), 8.0, 3.8),
    "rv_breakdown": Case((2, 101), (2, 101), 8.0, 2.5),
    "link_lost": Case((101,), (101,), 8.0, 4.1),
    # no intruder: the bound counts from the join (t = 25 s)
    "leave_join": Case((4,), (), 16.0, 10.4),
    "scale_20v_10uo": Case(tuple(range(101, 111)), tuple(range(101, 111)), 8.0, 4.1),
}
