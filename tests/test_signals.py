"""Timings / Phase / SignalPlan validation and the SignalController state machine (no SUMO)."""

from __future__ import annotations

import itertools

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from signal_marl.errors import ConfigurationError
from signal_marl.signals import CHANGE, KEEP, Phase, SignalController, SignalPlan, Timings

# A 4-link node: links 0 and 2 (west-east) form phase "A", links 1 and 3 (north-south) phase "B".
WE = (("W2C", "C2E"), ("E2C", "C2W"))
NS = (("N2C", "C2S"), ("S2C", "C2N"))
LINKS = (WE[0], NS[0], WE[1], NS[1])
GROUP_A = (0, 2)
GROUP_B = (1, 3)
CONFLICTS = [(i, j) for i in GROUP_A for j in GROUP_B]

GREEN_A = "GrGr"
YELLOW_A = "yryr"
GREEN_B = "rGrG"
YELLOW_B = "ryry"
ALL_RED = "rrrr"


def two_phase_plan(tls_id: str = "C") -> SignalPlan:
    return SignalPlan(tls_id, (Phase("A", WE), Phase("B", NS)))


class RecordingWriter:
    """Fake simulation: records every write and keeps the state currently shown."""

    def __init__(self) -> None:
        self.calls: list[tuple[int, str, str]] = []
        self.now = -1
        self.state: str | None = None

    def set_signal_state(self, tls_id: str, state: str) -> None:
        self.calls.append((self.now, tls_id, state))
        self.state = state


def run(controller: SignalController, actions, horizon_s: int):
    """Drive the controller second by second as the env does (decide when due, then apply).

    Returns (writer, decision times, shown state per second).
    """
    writer = RecordingWriter()
    actions = iter(actions)
    decisions: list[tuple[int, int]] = []
    shown: list[str | None] = []
    for t in range(horizon_s):
        writer.now = t
        if controller.is_due(t):
            action = next(actions, KEEP)
            decisions.append((t, action))
            controller.decide(t, action)
        controller.apply(t, writer)
        shown.append(writer.state)
    return writer, decisions, shown


# --------------------------------------------------------------------------------------------- Timings


def test_timings_defaults_are_the_papers():
    t = Timings()
    assert (t.min_green_s, t.yellow_s, t.all_red_s, t.max_green_s, t.decision_s) == (10, 4, 1, 60, 3)
    assert t.change_s == 15


def test_change_s_is_yellow_plus_all_red_plus_min_green():
    assert Timings(min_green_s=7, yellow_s=3, all_red_s=2).change_s == 12
    assert Timings(all_red_s=0).change_s == 14
    change = Timings(min_green_s=10.0, yellow_s=4.0).change_s
    assert change == 15
    assert isinstance(change, int)


def test_an_agents_timings_take_its_keep_step_and_max_out_and_keep_the_rest():
    scenario = Timings(min_green_s=7, max_green_s=50)
    assert scenario.for_agent(None, True) == Timings(min_green_s=7, max_green_s=50, max_out=True)
    assert scenario.for_agent(1, False) == Timings(min_green_s=7, max_green_s=50, decision_s=1)
    with pytest.raises(ConfigurationError, match="decision_s"):
        scenario.for_agent(0, False)


@pytest.mark.parametrize(
    ("field", "value"),
    [("min_green_s", 2.5), ("yellow_s", 2.5), ("all_red_s", 2.5), ("max_green_s", 60.5), ("decision_s", 2.5)],
)
def test_timings_reject_fractional_seconds(field, value):
    # max green above min green: its own check refuses it, not the comparison with min green
    with pytest.raises(ConfigurationError, match=f"{field} must be a whole number of seconds"):
        Timings(**{field: value})


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("min_green_s", 0),
        ("min_green_s", -5),
        ("yellow_s", 0),
        ("yellow_s", -1),
        ("all_red_s", -1),
        ("decision_s", 0),
        ("decision_s", -3),
    ],
)
def test_timings_reject_values_below_minimum(field, value):
    with pytest.raises(ConfigurationError, match=rf"{field} must be a whole number of seconds >= \d"):
        Timings(**{field: value})


def test_timings_reject_max_green_below_its_own_minimum_and_below_min_green():
    with pytest.raises(ConfigurationError, match=r"max_green_s must be a whole number of seconds >= 1"):
        Timings(min_green_s=1, max_green_s=0)
    with pytest.raises(ConfigurationError, match=r"max_green_s \(9\) must be >= min_green_s \(10\)"):
        Timings(max_green_s=9)


def test_all_red_may_be_zero():
    assert Timings(all_red_s=0).all_red_s == 0


@pytest.mark.parametrize("field", ["min_green_s", "yellow_s", "all_red_s", "max_green_s", "decision_s"])
@pytest.mark.parametrize("value", [True, False])
def test_timings_reject_bool(field, value):
    # min green 1 s: a bool max green is refused as such, not as below min green
    with pytest.raises(ConfigurationError, match=f"{field} must be a number of seconds"):
        Timings(**{"min_green_s": 1, field: value} if field != "min_green_s" else {field: value})


@pytest.mark.parametrize("value", ["10", None, [10]])
def test_timings_reject_non_numbers(value):
    with pytest.raises(ConfigurationError, match="min_green_s must be a number of seconds"):
        Timings(min_green_s=value)


@pytest.mark.parametrize("value", ["yes", 1, None])
def test_timings_reject_a_max_out_that_is_not_a_bool(value):
    with pytest.raises(ConfigurationError, match="max_out must be True or False"):
        Timings(max_out=value)


def test_timings_reject_max_green_below_min_green():
    with pytest.raises(ConfigurationError, match=r"max_green_s \(9\) must be >= min_green_s \(10\)"):
        Timings(min_green_s=10, max_green_s=9)
    assert Timings(min_green_s=10, max_green_s=10).max_green_s == 10


def test_timings_accept_integral_floats_as_whole_seconds():
    timings = Timings(min_green_s=12.0, yellow_s=4.0)
    assert type(timings.min_green_s) is int and type(timings.change_s) is int and timings.change_s == 17


def test_timings_reject_nan_with_configuration_error():
    with pytest.raises(ConfigurationError, match="min_green_s must be a whole number of seconds"):
        Timings(min_green_s=float("nan"))


def test_timings_reject_infinity_with_configuration_error():
    with pytest.raises(ConfigurationError, match="max_green_s must be a whole number of seconds"):
        Timings(max_green_s=float("inf"))


# ---------------------------------------------------------------------------------- Phase / SignalPlan


def test_phase_needs_a_green_movement():
    with pytest.raises(ConfigurationError, match="phase 'A' has no green movement"):
        Phase("A", ())


def test_plan_needs_two_phases():
    with pytest.raises(ConfigurationError, match="signal 'C' needs at least two phases, got 1"):
        SignalPlan("C", (Phase("A", WE),))
    with pytest.raises(ConfigurationError, match="got 0"):
        SignalPlan("C", ())


def test_plan_rejects_duplicate_phase_names():
    with pytest.raises(ConfigurationError, match="duplicate phase names"):
        SignalPlan("C", (Phase("A", WE), Phase("A", NS)))


def test_controller_rejects_unknown_movement():
    plan = SignalPlan("C", (Phase("A", WE), Phase("B", (("X2C", "C2Y"),))))
    with pytest.raises(ConfigurationError, match=r"phase 'B' of signal 'C'.*\('X2C', 'C2Y'\)"):
        SignalController(plan, Timings(), LINKS)


def test_controller_rejects_a_plan_that_never_serves_a_movement():
    plan = SignalPlan("C", (Phase("A", WE), Phase("B", NS[:1])))  # S2C -> C2N is in no phase
    with pytest.raises(
        ConfigurationError, match=r"signal 'C'.s plan never gives green to \[\('S2C', 'C2N'\)\]"
    ):
        SignalController(plan, Timings(), LINKS)


# ---------------------------------------------------------------------------------- controller basics


def test_reset_state():
    c = SignalController(two_phase_plan(), Timings(), LINKS)
    assert c.num_phases == 2
    assert (c.phase, c.green_start_s, c.next_decision_s, c.counter) == (0, 0, 10, 0)
    c.reset(100)
    assert (c.phase, c.green_start_s, c.next_decision_s, c.counter) == (0, 100, 110, 0)
    w = RecordingWriter()
    c.apply(99, w)
    assert w.calls == []
    w.now = 100
    c.apply(100, w)
    assert w.calls == [(100, "C", GREEN_A)]
    c.apply(101, w)  # nothing pending any more
    assert len(w.calls) == 1


def test_is_due():
    c = SignalController(two_phase_plan(), Timings(), LINKS)
    assert [t for t in range(0, 12) if c.is_due(t)] == [10, 11]
    c.decide(10, KEEP)
    assert not c.is_due(12)
    assert c.is_due(13)
    c.decide(13, CHANGE)
    assert not c.is_due(27)
    assert c.is_due(28)


def test_decide_when_not_due_is_refused():
    c = SignalController(two_phase_plan(), Timings(), LINKS)
    with pytest.raises(AssertionError):
        c.decide(9, KEEP)


def test_max_out_ends_a_green_at_max_green_whatever_the_agent_says():
    c = SignalController(two_phase_plan(), Timings(decision_s=1, max_out=True), LINKS)
    assert not c.must_change(59) and c.must_change(60)
    _, decisions, shown = run(c, [KEEP] * 100, horizon_s=80)
    assert decisions[:2] == [(10, KEEP), (11, KEEP)] and decisions[50] == (60, KEEP)
    assert c.greens == [(0, 0, 60)]  # the keep at 60 s was taken as a change
    assert shown[59] == GREEN_A and shown[60:64] == [YELLOW_A] * 4 and shown[64] == ALL_RED
    assert shown[65] == GREEN_B and not c.must_change(decisions[51][0])
    # 3 s keeps: the first decision at or after 60 s is at 61 s (10 + 17 x 3).
    c = SignalController(two_phase_plan(), Timings(max_out=True), LINKS)
    run(c, [KEEP] * 100, horizon_s=80)
    assert c.greens == [(0, 0, 61)]
    # Without max_out the same keeps hold the green.
    c = SignalController(two_phase_plan(), Timings(decision_s=1), LINKS)
    run(c, [KEEP] * 100, horizon_s=80)
    assert c.greens == [] and c.phase == 0 and not c.must_change(79)


def test_keep_sequence_writes_nothing_and_moves_decision_3s():
    c = SignalController(two_phase_plan(), Timings(), LINKS)
    writer, decisions, shown = run(c, [KEEP, KEEP, KEEP], horizon_s=20)
    assert writer.calls == [(0, "C", GREEN_A)]
    assert decisions == [(10, KEEP), (13, KEEP), (16, KEEP), (19, KEEP)]
    assert shown == [GREEN_A] * 20
    assert c.phase == 0
    assert c.next_decision_s == 22
    assert c.elapsed_green_s(19) == 19


def test_change_sequence_yellow_all_red_then_next_green():
    c = SignalController(two_phase_plan(), Timings(), LINKS)
    writer, decisions, shown = run(c, [KEEP, CHANGE, KEEP], horizon_s=32)
    # t=10 keep -> next decision 13; t=13 change: yellow 13..16, all-red 17, green B from 18,
    # next decision 13 + 15 = 28 (keep) -> 31.
    assert writer.calls == [
        (0, "C", GREEN_A),
        (13, "C", YELLOW_A),
        (17, "C", ALL_RED),
        (18, "C", GREEN_B),
    ]
    assert decisions == [(10, KEEP), (13, CHANGE), (28, KEEP), (31, KEEP)]
    assert shown[:13] == [GREEN_A] * 13
    assert shown[13:17] == [YELLOW_A] * 4
    assert shown[17:18] == [ALL_RED]
    assert shown[18:] == [GREEN_B] * 14
    assert c.phase == 1
    assert c.green_start_s == 18


def test_change_without_all_red():
    c = SignalController(two_phase_plan(), Timings(all_red_s=0), LINKS)
    writer, decisions, _ = run(c, [CHANGE], horizon_s=25)
    assert writer.calls == [(0, "C", GREEN_A), (10, "C", YELLOW_A), (14, "C", GREEN_B)]
    assert decisions == [(10, CHANGE), (24, KEEP)]


def test_in_transition_and_elapsed_green():
    c = SignalController(two_phase_plan(), Timings(), LINKS)
    assert not c.in_transition(0)
    assert c.elapsed_green_s(0) == 0
    assert c.elapsed_green_s(10) == 10
    c.decide(10, CHANGE)  # yellow 10..13, all-red 14, green from 15
    assert [t for t in range(10, 18) if c.in_transition(t)] == [10, 11, 12, 13, 14]
    assert [c.elapsed_green_s(t) for t in range(10, 18)] == [0, 0, 0, 0, 0, 0, 1, 2]
    assert c.next_decision_s == 25


def test_cycles_through_three_phases():
    # Phase P0 = links 0,1; P1 = links 1,2 (link 1 shared, stays green); P2 = link 3.
    m = [("a", "x"), ("b", "x2"), ("c", "y"), ("d", "z")]
    plan = SignalPlan("J", (Phase("P0", (m[0], m[1])), Phase("P1", (m[1], m[2])), Phase("P2", (m[3],))))
    c = SignalController(plan, Timings(), m)
    writer, decisions, _ = run(c, [CHANGE, CHANGE, CHANGE, KEEP], horizon_s=56)
    assert [t for t, _ in decisions] == [10, 25, 40, 55]
    assert writer.calls == [
        (0, "J", "GGrr"),
        (10, "J", "yGrr"),  # P0 -> P1: the shared link keeps its green
        (14, "J", "rGrr"),
        (15, "J", "rGGr"),
        (25, "J", "ryyr"),  # P1 -> P2
        (29, "J", "rrrr"),
        (30, "J", "rrrG"),
        (40, "J", "rrry"),  # P2 -> P0, wrapping around
        (44, "J", "rrrr"),
        (45, "J", "GGrr"),
    ]
    assert c.phase == 0


def test_a_phase_choice_goes_straight_to_that_phase_and_the_current_one_keeps_it():
    m = [("a", "x"), ("b", "x2"), ("c", "y"), ("d", "z")]
    plan = SignalPlan("J", (Phase("P0", (m[0], m[1])), Phase("P1", (m[1], m[2])), Phase("P2", (m[3],))))
    c = SignalController(plan, Timings(), m)
    writer = RecordingWriter()
    choices = {10: 0, 13: 2, 28: 0, 43: 0}  # keep P0, then P2 (skipping P1), back to P0, keep it
    for t in range(45):
        writer.now = t
        if c.is_due(t):
            c.choose(t, choices[t])
        c.apply(t, writer)
    assert writer.calls == [
        (0, "J", "GGrr"),
        (13, "J", "yyrr"),  # P0 -> P2: nothing of P0 stays green
        (17, "J", "rrrr"),
        (18, "J", "rrrG"),
        (28, "J", "rrry"),
        (32, "J", "rrrr"),
        (33, "J", "GGrr"),
    ]
    assert c.greens == [(0, 0, 13), (2, 18, 28)]
    assert c.next_decision_s == 46


def test_keeping_a_maxed_out_green_by_phase_choice_is_a_change_to_the_next_phase():
    c = SignalController(two_phase_plan(), Timings(max_out=True), LINKS)
    t = 10
    while t < 60:
        c.choose(t, 0)
        t = c.next_decision_s
    assert c.must_change(t)
    c.choose(t, 0)
    assert c.phase == 1


def test_counter_beyond_max_green():
    c = SignalController(two_phase_plan(), Timings(), LINKS)
    counters = {}
    t = 10
    while t <= 67:  # keep decisions at 10, 13, ..., 58, 61, 64, 67
        counters[t] = c.mark_decision(t)
        c.decide(t, KEEP)
        t = c.next_decision_s
    assert all(counters[t] == 0 for t in range(10, 59, 3))
    assert (counters[61], counters[64], counters[67]) == (1, 2, 3)
    assert c.counter == 3
    c.decide(70, CHANGE)  # green B starts at 75
    assert c.counter == 0
    assert c.next_decision_s == 85
    assert c.mark_decision(85) == 0  # elapsed green 10 s


def test_counter_is_strictly_beyond_max_green():
    c = SignalController(two_phase_plan(), Timings(decision_s=5), LINKS)
    seen = []
    for t in range(10, 75, 5):  # 10, 15, ..., 70
        seen.append((t, c.mark_decision(t)))
        c.decide(t, KEEP)
    # elapsed green == 60 is not beyond the 60 s maximum; 65 and 70 are.
    assert seen[-3:] == [(60, 0), (65, 1), (70, 2)]
    assert all(n == 0 for _, n in seen[:-2])


def test_counter_with_custom_max_green_after_a_change():
    c = SignalController(two_phase_plan(), Timings(min_green_s=5, max_green_s=8, decision_s=2), LINKS)
    c.decide(5, CHANGE)  # yellow 5..8, all-red 9, green B from 10, next decision 15
    assert c.green_start_s == 10
    values = []
    for t in (15, 17, 19, 21):  # elapsed 5, 7, 9, 11
        values.append(c.mark_decision(t))
        c.decide(t, KEEP)
    assert values == [0, 0, 1, 2]


# ------------------------------------------------------------------------------------ property test


def _runs(shown):
    """(state, start, length) for each maximal run of equal states."""
    out, t = [], 0
    for state, group in itertools.groupby(shown):
        n = len(list(group))
        out.append((state, t, n))
        t += n
    return out


@settings(max_examples=150, deadline=None)
@given(
    yellow=st.integers(1, 5),
    all_red=st.integers(0, 3),
    min_green=st.integers(1, 12),
    extra_max=st.integers(0, 30),
    decision=st.integers(1, 6),
    actions=st.lists(st.sampled_from([KEEP, CHANGE]), max_size=80),
)
def test_safety_properties(yellow, all_red, min_green, extra_max, decision, actions):
    timings = Timings(
        min_green_s=min_green,
        yellow_s=yellow,
        all_red_s=all_red,
        max_green_s=min_green + extra_max,
        decision_s=decision,
    )
    horizon = 240
    c = SignalController(two_phase_plan(), timings, LINKS)
    writer = RecordingWriter()
    actions_iter = iter(actions)
    shown: list[str] = []
    changes: list[int] = []
    for t in range(horizon):
        writer.now = t
        if c.is_due(t):
            action = next(actions_iter, KEEP)
            if action == CHANGE:
                changes.append(t)
            c.decide(t, action)
        c.apply(t, writer)
        shown.append(writer.state)
        # Controller bookkeeping agrees with what is shown.
        assert c.in_transition(t) == (writer.state not in (GREEN_A, GREEN_B))

    assert all(s in (GREEN_A, YELLOW_A, ALL_RED, GREEN_B, YELLOW_B) for s in shown)
    # Never a conflicting pair both showing something other than red (in particular never both green).
    for s in shown:
        for i, j in CONFLICTS:
            assert not (s[i] == "G" and s[j] == "G")
            assert s[i] == "r" or s[j] == "r"

    runs = _runs(shown)
    assert runs[0][0] == GREEN_A and runs[0][1] == 0
    yellow_starts = [start for state, start, _ in runs if state in (YELLOW_A, YELLOW_B)]
    assert yellow_starts == changes

    for k, (state, _start, length) in enumerate(runs):
        final = k == len(runs) - 1
        if state in (GREEN_A, GREEN_B):
            if not final:
                # A green lasts its minimum green plus whole keep steps before the change.
                assert length >= min_green
                assert (length - min_green) % decision == 0
                assert runs[k + 1][0] == (YELLOW_A if state == GREEN_A else YELLOW_B)
        elif state in (YELLOW_A, YELLOW_B):
            assert k > 0 and runs[k - 1][0] == (GREEN_A if state == YELLOW_A else GREEN_B)
            if not final:
                assert length == yellow
            else:
                assert length <= yellow
            if final:
                continue
            nxt = GREEN_B if state == YELLOW_A else GREEN_A
            if all_red:
                red_state, _, red_length = runs[k + 1]
                assert red_state == ALL_RED
                if k + 1 < len(runs) - 1:
                    assert red_length == all_red
                    assert runs[k + 2][0] == nxt
                else:
                    assert red_length <= all_red
            else:
                assert runs[k + 1][0] == nxt
        else:  # all red: only ever right after a yellow
            assert all_red > 0
            assert runs[k - 1][0] in (YELLOW_A, YELLOW_B)

    # Every change is decided at least min green after the green started, and the first decision
    # after a change waits exactly for the full minimum green of the new phase.
    greens = [(start, length) for state, start, length in runs if state in (GREEN_A, GREEN_B)]
    for change in changes:
        start = max(s for s, _ in greens if s <= change)
        assert change - start >= min_green
