import warnings

import pytest

from exoapp.model.device import load_device


@pytest.fixture(scope="session")
def sim_rig():
    return load_device("sim_rig")


@pytest.fixture(scope="session")
def thesis_rig():
    return load_device("thesis_rig")


@pytest.fixture(autouse=True)
def _quiet_model_warnings():
    from exoapp.model.muscles import ModelWarning

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ModelWarning)
        yield
