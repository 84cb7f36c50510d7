"""Discovery: profile directories, EXOAPP_PROFILE_PATH, Python modules, entry points."""

import math
import textwrap

import pytest

from exoapp.errors import ProfileError
from exoapp.profile.api import ProfileState
from exoapp.profile.registry import (ENV_VAR, discover, load_profile, profile_dirs,
                                     shipped_profile_dir)

TOML = """
[profile]
name = "{name}"
muscle = "rectus_femoris"
rom_deg = [-90, -45]
[force]
formula = "{force}"
"""

PY = '''
import math
from exoapp.profile.api import Profile, ProfileParam

class Alpha(Profile):
    name = "py_alpha"
    muscles = ("rectus_femoris",)
    rom_rad = (-math.pi / 2, -math.pi / 4)
    def _force(self, state, p):
        return 111.0

class Beta(Alpha):
    name = "py_beta"
    def _force(self, state, p):
        return 222.0
'''


def put(d, name, text):
    d.mkdir(parents=True, exist_ok=True)
    (d / name).write_text(textwrap.dedent(text), encoding="utf-8")
    return d / name


@pytest.fixture
def no_env(monkeypatch):
    monkeypatch.delenv(ENV_VAR, raising=False)


def test_shipped_directory_found_from_anywhere(no_env, monkeypatch, tmp_path):
    monkeypatch.chdir(tmp_path)
    d = shipped_profile_dir()
    assert d is not None and (d / "table4_set1.toml").is_file()
    names = discover(entry_points=False).names()
    assert {f"table4_set{i}" for i in range(1, 10)} <= set(names)
    assert {"example_eccentric", "example_pyramid", "example_table",
            "example_two_muscle"} <= set(names)
    assert not discover(entry_points=False).problems


def test_dirs_order_env_and_option(no_env, monkeypatch, tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    put(a, "mine.toml", TOML.format(name="mine", force="100"))
    put(b, "mine.toml", TOML.format(name="mine", force="200"))
    put(b, "other.toml", TOML.format(name="other", force="300"))
    monkeypatch.setenv(ENV_VAR, f"{b}")
    dirs = profile_dirs([a])
    assert [how for _, how in dirs][:2] == ["--profile-dir", ENV_VAR]
    d = discover([a], entry_points=False)
    e = {x.name: x for x in d.entries}
    assert e["mine"].origin == str(a / "mine.toml") and e["mine"].found_by == "--profile-dir"
    assert e["other"].found_by == ENV_VAR
    assert any("ignored: the name is taken" in str(p) for p in d.problems)
    assert load_profile("mine", [a]).desired(ProfileState(-1.0)).force_N == 100.0


def test_python_modules_and_broken_files_are_skipped(no_env, tmp_path):
    d = tmp_path / "p"
    put(d, "two.py", PY)
    put(d, "boom.py", "raise RuntimeError('kaboom')\n")
    put(d, "syntax.py", "def (:\n")
    put(d, "exits.py", "import sys\nsys.exit(3)\n")
    put(d, "empty.py", "x = 1\n")
    put(d, "_private.py", "raise RuntimeError('never imported')\n")
    put(d, "bad.toml", TOML.format(name="bad", force="knee.real"))
    put(d, "wrongmuscle.py", PY.replace("rectus_femoris", "deltoid"))
    put(d, "good.toml", TOML.format(name="good", force="5"))
    disc = discover([d], entry_points=False)
    names = disc.names()
    assert {"py_alpha", "py_beta", "good"} <= set(names)
    probs = "\n".join(str(p) for p in disc.problems)
    assert "boom.py" in probs and "RuntimeError: kaboom" in probs and "(line 1)" in probs
    assert "syntax.py" in probs and "SyntaxError" in probs
    assert "exits.py" in probs and "SystemExit" in probs
    assert "empty.py" in probs and "no Profile subclass" in probs
    assert "bad.toml:7:" in probs and "attribute access" in probs
    assert "unknown muscle 'deltoid'" in probs
    assert "_private" not in probs
    for p in disc.problems:
        assert "\n" not in str(p)
    alpha = disc.get("py_alpha")
    assert alpha.kind == "python" and alpha.origin == str(d / "two.py")
    assert alpha.desired(ProfileState(-1.0)).force_N == 111.0
    with pytest.raises(ProfileError, match="could not be loaded"):
        disc.get("boom")
    with pytest.raises(ProfileError, match="unknown profile 'py_alfa'.*did you mean 'py_alpha'"):
        disc.get("py_alfa")


def test_load_by_path(no_env, tmp_path):
    t = put(tmp_path, "x.toml", TOML.format(name="x", force="42"))
    assert load_profile(str(t)).desired(ProfileState(-1.0)).force_N == 42.0
    py = put(tmp_path, "two.py", PY)
    assert load_profile(f"{py}:py_beta").desired(ProfileState(-1.0)).force_N == 222.0
    with pytest.raises(ProfileError, match="defines 2 profiles"):
        load_profile(str(py))
    with pytest.raises(ProfileError, match="no profile 'nope'"):
        load_profile(f"{py}:nope")
    with pytest.raises(ProfileError, match="not found"):
        load_profile(str(tmp_path / "missing.toml"))
    with pytest.raises(ProfileError, match="not a profile file"):
        load_profile(str(put(tmp_path, "x.txt", "hello")))


def test_missing_directory_reported(no_env, tmp_path):
    d = discover([tmp_path / "nowhere"], entry_points=False)
    assert any("not found" in str(p) for p in d.problems)


@pytest.fixture
def fake_distribution(tmp_path, monkeypatch):
    """An installed distribution exposing two exoapp.profiles entry points, one broken."""
    site = tmp_path / "site"
    put(site, "fake_exo_plugin.py", PY.replace("py_alpha", "ep_alpha")
        .replace("py_beta", "ep_beta"))
    info = site / "fake_exo_plugin-1.0.dist-info"
    put(info, "METADATA", "Metadata-Version: 2.1\nName: fake-exo-plugin\nVersion: 1.0\n")
    put(info, "entry_points.txt", "[exoapp.profiles]\n"
        "ep_alpha = fake_exo_plugin:Alpha\n"
        "ep_module = fake_exo_plugin\n"
        "ep_broken = fake_exo_missing_module:Thing\n")
    monkeypatch.syspath_prepend(str(site))
    yield site
    import sys
    sys.modules.pop("fake_exo_plugin", None)


def test_entry_points(no_env, fake_distribution):
    d = discover()
    e = {x.name: x for x in d.entries}
    assert e["ep_alpha"].found_by == "entry point"
    assert e["ep_alpha"].origin == "entry point ep_alpha = fake_exo_plugin:Alpha"
    assert "ep_beta" in e                                  # from the module entry point
    assert any("ep_broken" in str(p) and "ModuleNotFoundError" in str(p)
               for p in d.problems)
    assert any("ep_alpha" in str(p) and "taken" in str(p) for p in d.problems)
    assert load_profile("ep_beta").desired(ProfileState(-math.pi / 2)).force_N == 222.0


def test_lookup_by_name_refuses_a_bad_search_path_entry(no_env, monkeypatch, tmp_path):
    from exoapp.errors import InputError

    t = put(tmp_path, "x.toml", TOML.format(name="x", force="42"))
    with pytest.raises(InputError, match=r"--profile-dir .*nowhere: no such directory"):
        load_profile("table4_set1", [tmp_path / "nowhere"])
    monkeypatch.setenv(ENV_VAR, str(t))
    with pytest.raises(InputError, match=rf"{ENV_VAR} entry '{t}': not a directory"):
        load_profile("table4_set1")
    assert load_profile(str(t)).name == "x"       # a file path does not search
    assert any(str(t) in str(p) for p in discover(entry_points=False).problems)  # no raise
