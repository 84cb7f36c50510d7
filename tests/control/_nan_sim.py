"""The simulator backend whose load cell reads NaN from 0.3 s on (a broken channel during
a calibration: ``tests/control/test_calibration.py``)."""

import dataclasses
import math

from exoapp.io.sim_backend import SimBackend


class NanForceSim(SimBackend):
    name = "nan_force_sim"

    def _read(self):
        s = super()._read()
        return dataclasses.replace(s, force_N=math.nan) if s.t_s >= 0.3 else s
