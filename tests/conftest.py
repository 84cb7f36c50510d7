import warnings

import pytest

from exoapp.model.muscles import ModelWarning, load_model


@pytest.fixture(scope="session")
def model():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ModelWarning)
        return load_model()
