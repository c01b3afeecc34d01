"""The device's fault codes, generated from device/core/safety/faults.json: do not edit.

Regenerate with ``python -m rehap_gateway.protocol.faults_gen
device/core/safety/faults.json``; use them through ``faults.py``."""

from enum import IntEnum

__all__ = ["FAULT_TABLE", "FaultCode"]


class FaultCode(IntEnum):
    """A latched fault as state_report.fault_code and fault_raised carry it."""

    NONE = 0
    EMERGENCY_STOP = 1
    HARD_ENVELOPE = 2
    SOFT_LIMIT = 3
    OVERSPEED = 4
    FOLLOWING_ERROR = 5
    STALL = 6
    ENCODER_QUADRATURE = 7
    ENCODER_JUMP = 8
    RUNAWAY = 9
    TASK_OVERRUN = 10
    HOST_SILENCE = 11
    INTERNAL = 12


# code: (name, summary, threshold, clears_when)
FAULT_TABLE = {
    0: ('none', 'No fault.', '-', '-'),
    1: ('emergency_stop', 'The host sent e-stop.', 'Immediately, in the comm task that decodes the command.', 'Always (the cause is the command itself).'),
    2: ('hard_envelope', "A measured angle is beyond the device's hard envelope (envelope.json).", '|beyond envelope| > hard_envelope_margin_deg (1.0 deg), no debounce: within one PD period.', 'The measured angle is back inside envelope + margin.'),
    3: ('soft_limit', "A measured angle is beyond the run's soft limit (the patient's range of motion).", '|beyond soft limit| > soft_limit_margin_deg (2.0 deg), no debounce: within one PD period.', 'The measured angle is back inside soft limit + margin (or a new configuration widens the range).'),
    4: ('overspeed', "A measured speed is above the run's speed limit.", 'The encoder counts prove a mean speed > overspeed_factor (1.2) x v_max over the last 20 ms or 50 ms, for >= overspeed_time_ms (20 ms).', 'Always (motors are off).'),
    5: ('following_error', 'The measured angle does not follow the reference.', '|ref - measured| > max(following_min_deg (4 deg), following_deg_at_vmax (8 deg) x |v_cmd| / v_max) for >= following_time_ms (100 ms).', 'Always (motors are off).'),
    6: ('stall', 'The motor drives hard but the link does not move.', '|duty| >= stall_duty (0.30) with <= stall_counts (2) encoder counts of motion, for >= stall_time_ms (200 ms) once the reference has moved > stall_counts + 1 counts, else for >= stall_rest_time_ms (1000 ms).', 'Always (motors are off).'),
    7: ('encoder_quadrature', 'The quadrature decoder saw an impossible transition: the position is no longer trusted.', "The decoder's quadrature-error flag, checked every PD period.", 'The decoder no longer reports the error (on the Due: after a reset).'),
    8: ('encoder_jump', 'The encoder count jumped further in one PD period than the link can move (lost or noisy encoder).', '|count step| > max(encoder_jump_counts (3), encoder_jump_speed_deg_s (120 deg/s) x PD period x counts_per_deg).', 'Always (motors are off); unlock re-reads the position.'),
    9: ('runaway', 'The link moves against the drive: a worm gear cannot back-drive, so the motor or encoder is wired the wrong way round.', 'duty and measured velocity of opposite sign with |duty| >= runaway_duty (0.25) and |v| >= runaway_speed_deg_s (3 deg/s) for >= runaway_time_ms (100 ms).', 'Always (motors are off).'),
    10: ('task_overrun', 'A control task missed its deadline: the timing the safety checks rely on is gone.', 'Any missed deadline reported by the scheduler while the motors are enabled (IDLE, RUNNING, HELD); with them off it is only counted.', 'Always (the watchdog was not kicked for the overrun cycle).'),
    11: ('host_silence', 'No valid frame from the host while the motors were enabled.', 'host_hold_ms (300 ms) of silence: hold; host_fault_ms (1000 ms): motors off and this fault.', 'Always (the clear-fault command proves the host is back).'),
    12: ('internal', 'A non-finite number (NaN or infinity) reached the control path.', 'Any non-finite reference, measurement or duty.', 'Always (motors are off).'),
}
