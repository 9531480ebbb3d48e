"""Classic fixed-step RK4 over the augmented state with the inputs held (ZOH)."""
import numpy as np

from .dynamics import augmented_rhs
from .jit import jit
from .layout import N_STATE


@jit
def rk4_step(t, y, c, u1, u2, u3, u4, omr, dt, k1, k2, k3, k4, tmp):
    """Advance ``y`` (length N_STATE) in place from t to t + dt.

    The inputs U1..U4 and Ωr are constant over the step; the disturbances are
    evaluated at the stage times t, t + dt/2, t + dt/2, t + dt.
    """
    h2 = 0.5 * dt
    augmented_rhs(t, y, c, u1, u2, u3, u4, omr, k1)
    for i in range(N_STATE):
        tmp[i] = y[i] + h2 * k1[i]
    augmented_rhs(t + h2, tmp, c, u1, u2, u3, u4, omr, k2)
    for i in range(N_STATE):
        tmp[i] = y[i] + h2 * k2[i]
    augmented_rhs(t + h2, tmp, c, u1, u2, u3, u4, omr, k3)
    for i in range(N_STATE):
        tmp[i] = y[i] + dt * k3[i]
    augmented_rhs(t + dt, tmp, c, u1, u2, u3, u4, omr, k4)
    h6 = dt / 6.0
    for i in range(N_STATE):
        y[i] = y[i] + h6 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])


@jit
def rk4_scratch():
    """Fresh work arrays for :func:`rk4_step`: the state y and k1..k4, tmp."""
    return (np.empty(N_STATE), np.empty(N_STATE), np.empty(N_STATE), np.empty(N_STATE),
            np.empty(N_STATE), np.empty(N_STATE))
