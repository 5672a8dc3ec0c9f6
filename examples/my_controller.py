"""A user's controller in one small class: position PD with gravity feed-forward.

Run it next to the paper's controllers:

    maryland-bench compare --controllers 'pid,fopid,examples/my_controller.py:GravityPD(kp=250)'

The runner calls `reset` once and `update` exactly once per control period; `update`
returns the three motor voltages (V), which the runner clips to ±V_max.
"""

import numpy as np

from maryland_mj.controllers import JointController


class GravityPD(JointController):
    """V = KP (θ_d − θ) + KD (θ̇_d − θ̇) + V_ff, V_ff the model's steady-state voltage."""

    name = "gravity_pd"

    def __init__(self, kp: float = 200.0, kd: float = 4.0, use_feedforward: bool = True):
        super().__init__(error="position")
        self.kp, self.kd, self.use_feedforward = kp, kd, use_feedforward

    def update(self, obs):
        voltage = self.kp * (obs.theta_des - obs.theta) + self.kd * (obs.omega_des - obs.omega)
        if self.use_feedforward:
            voltage = voltage + obs.voltage_ff
        return voltage


class Silent(JointController):
    """No voltage at all: shows what gravity does to the unpowered manipulator."""

    name = "silent"

    def update(self, obs):
        return np.zeros(3)
