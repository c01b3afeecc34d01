"""The job runner's off-loop gate: whenever ``JobRunner._idle_for`` lets a
report skip the loop, ``_follow`` would have done nothing with it (no
segment sent, no transition, no publication), over random report
sequences, acks and the cancel / hold requests commands set. (Removing any
of the device's state, configuration, credits or the acks from the key
fails it.)"""

from __future__ import annotations

import copy
from unittest import mock

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import rehap_gateway.jobs.runner as runner_mod
from rehap_gateway.jobs.model import Job, JobRequest, JobState
from rehap_gateway.jobs.runner import JobRunner
from rehap_gateway.protocol import DeviceState, StateReport
from rehap_routines import Limits, LinkLimits, check

LIMITS = Limits(femur=LinkLimits(min_deg=-5, max_deg=60, max_speed_deg_s=20),
                tibia=LinkLimits(min_deg=-10, max_deg=90, max_speed_deg_s=20))
ROUTINE = "t0.6a1b1\nt0.6a0b0\n" * 4
COMPILED = check(ROUTINE, "<r>", LIMITS)
CRC = 0xABC
FIRST = 100


# Fakes of just what _idle_for and _follow read or call: the clock, the link's
# acks, and submit (which hands out tickets as the real sender does).
class Clock:
    now = 10_000


class Sender:
    def __init__(self):
        self.acknowledged_through = 0


class Link:
    def __init__(self):
        self.sender = Sender()
        self.acked_at_message = 0


class Conn:
    def __init__(self):
        self.link = Link()


class Control:
    def __init__(self):
        self.connection = Conn()
        self.owner = "job"
        self.submitted = []
        self.next_ticket = 1

    def on_report(self, fn, off_loop_gate=None):
        pass

    def on_event(self, fn):
        pass

    def on_link(self, fn):
        pass

    def submit(self, message):
        self.submitted.append(message)
        t = self.next_ticket
        self.next_ticket += 1
        return t


def make_report(state, credits, seg, elapsed, lcs, crc):
    return StateReport(
        device_time_us=0, state=state, queue_credits=credits, fault_code=3 if state == DeviceState.FAULT else 0,
        config_crc=crc, segment_id=seg, segment_elapsed_ms=elapsed, femur_reference_deg=0.0,
        femur_position_deg=0.0, femur_velocity_deg_s=0.0, femur_output_duty=0.0, tibia_reference_deg=0.0,
        tibia_position_deg=0.0, tibia_velocity_deg_s=0.0, tibia_output_duty=0.0, frames_accepted=0, bad_frames=0,
        naks_sent=0, overruns=0, tx_dropped=0, faults_raised=0, events_emitted=0, commands_rejected=0,
        last_completed_segment_id=lcs, position_valid=1)


SEGMENT_IDS = [0] + list(range(FIRST, FIRST + len(COMPILED.segments)))
report_st = st.tuples(
    st.sampled_from([DeviceState.IDLE, DeviceState.RUNNING, DeviceState.HELD, DeviceState.FAULT, DeviceState.LOCKED]),
    st.integers(0, 8), st.sampled_from(SEGMENT_IDS), st.integers(0, 700),
    st.sampled_from(SEGMENT_IDS), st.sampled_from([CRC, CRC, CRC, 0x123]))
action_st = st.one_of(
    st.tuples(st.just("report"), report_st, st.integers(0, 25), st.booleans()),
    st.tuples(st.just("ack"), st.integers(0, 3)),
    st.tuples(st.just("cancel")),
    st.tuples(st.just("hold"), st.sampled_from(["", "held by request", "patient discomfort"])),
)


def job_fields(job):
    return (job.state, job.reason, job.sent, list(job.tickets), job.cancel_requested, job.hold_requested)


@settings(max_examples=1500, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(action_st, min_size=1, max_size=60), st.integers(0, 8))
def test_a_report_the_gate_lets_skip_the_loop_is_one_follow_would_ignore(actions, first_credits) -> None:
    clock = Clock()
    with mock.patch.object(runner_mod, "monotonic_ms", lambda: clock.now):
        _play(actions, first_credits, clock)


def _play(actions, first_credits, clock) -> None:
    control = Control()
    runner = JobRunner(control)
    job = Job("job-x", JobRequest(ROUTINE, LIMITS), COMPILED)
    job.config_crc = CRC
    job.first_segment_id = FIRST
    job.state = JobState.RUNNING
    runner.job = job
    runner._stream(job, make_report(DeviceState.IDLE, first_credits, 0, 0, 0, CRC), 0)
    sender = control.connection.link.sender
    for action in actions:
        if job.state.final:
            break
        kind = action[0]
        if kind == "ack":
            sender.acknowledged_through = min(control.next_ticket - 1, sender.acknowledged_through + action[1])
        elif kind == "cancel":
            job.cancel_requested = True
        elif kind == "hold":
            job.hold_requested = action[1]
        else:
            _, fields, dt, lag = action
            clock.now += dt
            r = make_report(*fields)
            # the frame's ack: now, or (general path, a later frame in the chunk acked more) one less
            frame_acked = sender.acknowledged_through
            if lag and frame_acked > 0:
                frame_acked -= 1
            if runner._idle_for(r):
                if job.state.final or job.first_segment_id == 0:
                    continue
                # what _follow would have done with it, on a clone
                c2 = Control()
                c2.connection.link.acked_at_message = frame_acked
                c2.connection.link.sender.acknowledged_through = sender.acknowledged_through
                shadow = JobRunner(c2)
                pubs = []
                shadow._on_job = lambda j, t: pubs.append(t)
                shadow.job = copy.deepcopy(job)
                shadow._last_progress_ms = runner._last_progress_ms
                before = job_fields(shadow.job)
                shadow._follow(r)
                assert not c2.submitted, ("skipped a report that streams", fields, before)
                assert not pubs, ("skipped a report that publishes", fields, before, job_fields(shadow.job))
                assert job_fields(shadow.job) == before, ("skipped a report _follow acts on", fields, before)
            else:
                control.connection.link.acked_at_message = frame_acked
                runner._on_report(r)
