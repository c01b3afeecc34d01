"""Jobs: one routine run on the patient, and the commands around it.

One concern per module:

- ``model.py``     what a job is: :class:`JobRequest`, :class:`PatientSettings`,
  :class:`JobState`, :class:`Job` (its progress), :class:`CommandRefused`;
- ``checks.py``    the gateway's own segment checks in the device's float32
  arithmetic, the sealed ``configure``, the device's refusals in words;
- ``control.py``   :class:`DeviceControl`: the gateway's view of the device
  and a command's outcome, shared by everything that commands it;
- ``runner.py``    :class:`JobRunner`: compiling, configuring, streaming
  with credit flow control, following reports (the job state machine);
- ``commands.py``  :class:`DeviceCommands`: hold, resume, cancel, e-stop,
  discomfort, clear_fault and set_position.

Everything is importable from ``rehap_gateway.jobs`` as before.
"""

from .checks import check_envelope, check_segments, describe_rejection, make_configure
from .commands import SETTLE_TIMEOUT_S, DeviceCommands
from .control import COMMAND_TIMEOUT_S, DeviceControl
from .model import CommandRefused, Job, JobRequest, JobState, PatientSettings
from .runner import MAX_UNACKED_SEGMENTS, PROGRESS_PERIOD_MS, JobRunner

__all__ = [
    "COMMAND_TIMEOUT_S",
    "CommandRefused",
    "DeviceCommands",
    "DeviceControl",
    "Job",
    "JobRequest",
    "JobRunner",
    "JobState",
    "MAX_UNACKED_SEGMENTS",
    "PROGRESS_PERIOD_MS",
    "PatientSettings",
    "SETTLE_TIMEOUT_S",
    "check_envelope",
    "check_segments",
    "describe_rejection",
    "make_configure",
]
