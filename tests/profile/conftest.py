import textwrap

import pytest


@pytest.fixture
def write(tmp_path):
    """write(name, toml_text) -> path of a profile file in a fresh directory."""
    def _write(name, text):
        p = tmp_path / name
        p.write_text(textwrap.dedent(text).lstrip(), encoding="utf-8")
        return p
    return _write
