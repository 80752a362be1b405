"""`tisa_core::kinematics::step` (model tisa-arc-v1) in float64, for the Python plan loops: the
model check (`check_model.py`) and the reference server (`bench/python/reference_server.py`)."""

import math


def sinc(u):
    return 1.0 - u * u / 6.0 if abs(u) < 1e-4 else math.sin(u) / u


def kinematic_step(state, accel, yaw_rate, dt):
    """(x, y, v, heading) after `dt` at constant acceleration and yaw rate, the speed never
    below 0 (a vehicle that stops within `dt` stays stopped)."""
    x, y, v, heading = state
    v = max(v, 0.0)
    v_end = v + accel * dt
    if v_end >= 0.0:
        moving, distance, v_next = dt, v * dt + 0.5 * accel * dt * dt, v_end
    else:  # stops at tau = v / |a|
        tau = v / -accel
        moving, distance, v_next = tau, 0.5 * v * tau, 0.0
    dtheta = yaw_rate * moving
    half = 0.5 * dtheta
    chord = distance * sinc(half)
    dx, dy = chord * math.cos(half), chord * math.sin(half)
    s, c = math.sin(heading), math.cos(heading)
    return (x + c * dx - s * dy, y + s * dx + c * dy, max(v + (v_next - v), 0.0), heading + dtheta)
