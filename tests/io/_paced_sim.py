"""The simulator backend paced like hardware (no lockstep, as nidaq/can) that appends every
command it hands to the valves to ``$EXOAPP_TEST_VALVE_LOG`` (one flushed line a write), so
what the valves were last told can be read after the process is gone
(``tests/io/test_can_cli.py``, ``hw check --move`` under signals)."""

import os

from exoapp.io.sim_backend import SimBackend


class PacedLoggingSim(SimBackend):
    name = "paced_logging_sim"
    supports_lockstep = False

    def _write(self, command):
        super()._write(command)
        with open(os.environ["EXOAPP_TEST_VALVE_LOG"], "a") as f:
            f.write(f"{command.valve_a_V} {command.valve_b_V} {command.source}\n")
