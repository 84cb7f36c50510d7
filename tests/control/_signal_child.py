"""Child process for the signal test: a real-time loop on the first-order double that runs
until a signal arrives; the double dumps its last command when the loop closes it."""

import sys

from exoapp.control.loop import ControlLoop, LoopConfig
from exoapp.control.reference import SineReference
from exoapp.control.safety import SafetyLimits, SafetySupervisor
from tests.control.helpers import ScriptedController
from tests.doubles import FirstOrderBackend


def main(dump: str) -> int:
    b = FirstOrderBackend().configure({"dump_path": dump})
    sup = SafetySupervisor(SafetyLimits(max_lateness_s=None, plugin_budget_s=None))
    loop = ControlLoop(b, ScriptedController(), SineReference(50, 250, 1.0), supervisor=sup,
                       config=LoopConfig(watchdog_s=None))
    state = {"said": False}

    def on_step(inp, n):
        if n == 200 and not state["said"]:
            state["said"] = True
            print("ready", flush=True)
    loop.controller.on_step = on_step
    try:
        res = loop.run()            # forever, until a signal
    finally:
        b.close()
    print(f"stopped_by={res.stopped_by} fault={res.fault.cause if res.fault else None}",
          flush=True)
    return 130 if res.stopped_by == "signal" else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1]))
