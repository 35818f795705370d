"""External disturbances (deterministic; any randomness belongs to the caller): wind and gusts.

The constant external force (W) and torque (B) are applied directly in `sitl.dynamics`; the wind acts
through the translational drag, F_drag = -K_t (v - v_wind) in W.
"""

from __future__ import annotations

import math

from sitl.vec import jit, refresh_stale_caches


@jit
def wind_w_m_s(t_s, steady, gust_peak, gust_start_s, gust_duration_s, sine_amp, sine_freq_hz):
    """Wind velocity in W (m/s) at time t_s: steady + 1-cosine gust + sinusoid (all 3-tuples in W, m/s).

    The 1-cosine gust is peak * (1 - cos(2 pi (t - t0) / T)) / 2 for t0 <= t <= t0 + T, else 0.
    """
    g = 0.0
    if gust_duration_s > 0.0 and gust_start_s <= t_s <= gust_start_s + gust_duration_s:
        g = 0.5 * (1.0 - math.cos(2.0 * math.pi * (t_s - gust_start_s) / gust_duration_s))
    s = math.sin(2.0 * math.pi * sine_freq_hz * t_s)
    return (
        steady[0] + g * gust_peak[0] + s * sine_amp[0],
        steady[1] + g * gust_peak[1] + s * sine_amp[1],
        steady[2] + g * gust_peak[2] + s * sine_amp[2],
    )


refresh_stale_caches(globals(), "disturbances")
