import fcntl
import warnings

import pytest

from exoapp.model.muscles import ModelWarning, load_model


@pytest.fixture(scope="session")
def model():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ModelWarning)
        return load_model()


@pytest.fixture(autouse=True)
def _real_time_tests_run_alone(request, tmp_path_factory):
    """A test marked ``realtime`` (a real-time loop judged on its timing) runs while no
    other test does: the pytest-xdist workers share this machine's 2 CPUs, and a real-time
    loop on a loaded machine overruns, as it would on a loaded rig. It takes the run's lock
    exclusively; every other test shares it (without xdist it costs a lock a test)."""
    lock = tmp_path_factory.getbasetemp().parent / "exoapp-realtime.lock"
    exclusive = request.node.get_closest_marker("realtime") is not None
    with open(lock, "a") as f:
        fcntl.flock(f, fcntl.LOCK_EX if exclusive else fcntl.LOCK_SH)
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)
