"""From a verified plan to what the slider servos consume: setpoints and the safe stop.

- :mod:`~prs3opt.stream.ruckig_stream`: the plan followed online by Ruckig at the control
  rate, within the slider velocity, acceleration and jerk limits;
- :mod:`~prs3opt.stream.recheck`: every limit re-checked on every setpoint, from the stream
  itself (forward kinematics, inverse dynamics with the load, drive thrust);
- :mod:`~prs3opt.stream.setpoints`: :func:`smooth_setpoints`, the two together as verified
  :class:`Setpoints`, and setpoints.csv;
- :mod:`~prs3opt.stream.safe_stop`: the jerk-limited stop to rest from any setpoint and its
  worst case over a stream.
"""

from prs3opt.stream.recheck import AngleBounds, StreamCheck, recheck_stream, stroke_envelope
from prs3opt.stream.ruckig_stream import (
    RUCKIG_SCALE,
    SliderLimits,
    Stream,
    resample,
    ruckig_stream,
    slider_limits,
    stream_failure,
)
from prs3opt.stream.safe_stop import (
    SafeStop,
    SafeStopEnvelope,
    StopProfiles,
    safe_stop,
    safe_stop_envelope,
    stop_profiles,
)
from prs3opt.stream.setpoints import (
    SETPOINT_HEADER,
    Deviation,
    Setpoints,
    smooth_setpoints,
    write_setpoints,
)

__all__ = [
    "SETPOINT_HEADER",
    "RUCKIG_SCALE",
    "AngleBounds",
    "SliderLimits",
    "Deviation",
    "Stream",
    "StreamCheck",
    "Setpoints",
    "StopProfiles",
    "SafeStop",
    "SafeStopEnvelope",
    "slider_limits",
    "resample",
    "ruckig_stream",
    "stream_failure",
    "stroke_envelope",
    "recheck_stream",
    "smooth_setpoints",
    "write_setpoints",
    "stop_profiles",
    "safe_stop",
    "safe_stop_envelope",
]
