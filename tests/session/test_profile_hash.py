"""Each set's profile content hash in the session manifest (next to ``profile_origin``), so
a later edit of a profile file can be told from the file that ran."""

from __future__ import annotations

import hashlib

from exoapp.profile.registry import shipped_profile_dir
from exoapp.session.protocol import load_protocol, protocol_to_dict
from exoapp.session.run import run_session
from exoapp.session.samples import read_session
from tests.session.quick import quick_head

PROTOCOL = quick_head("hash_quick") + """[controller]
name = "feedforward_pi"
[emg]
threshold_frac_mvc = 0.05
hold_s = 0.2
[timing]
dither_s = 0.3
rest_s = 0.3
"""


def _sha(path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _write(tmp_path, sets: str):
    path = tmp_path / "p.toml"
    path.write_text(PROTOCOL + sets)
    return path


def test_the_manifest_has_each_sets_profile_hash(tmp_path):
    """A declarative (TOML) profile and a Python profile file: the sha256 of each file."""
    path = _write(tmp_path, '[[sets]]\nprofile = "table4_set1"\nmode = "direct"\n'
                            'repetitions = 1\n'
                            '[[sets]]\nprofile = "example_pyramid"\nmode = "direct"\n'
                            'repetitions = 1\n')
    res = run_session(load_protocol(path), out_dir=tmp_path / "out", seed=1)
    sets = read_session(res.directory).manifest["protocol"]["sets"]
    toml, py = shipped_profile_dir() / "table4_set1.toml", \
        shipped_profile_dir() / "example_pyramid.py"
    assert [s["profile_origin"] for s in sets] == [str(toml), str(py)]
    assert [s["profile_sha256"] for s in sets] == [_sha(toml), _sha(py)]
    # next to profile_origin
    keys = list(sets[0])
    assert keys.index("profile_sha256") == keys.index("profile_origin") + 1


def test_the_hash_is_of_the_content_that_was_loaded(tmp_path):
    """A profile file edited after the protocol loaded it: the recorded hash is the loaded
    content's (what runs), and no longer the file's; a new load gets the new one."""
    src = (shipped_profile_dir() / "table4_set1.toml").read_text()
    mine = tmp_path / "mine.toml"
    mine.write_text(src.replace('name = "table4_set1"', 'name = "mine"'))
    before = _sha(mine)
    path = _write(tmp_path, '[[sets]]\nprofile = "mine.toml"\nmode = "direct"\n')
    p = load_protocol(path, check_feasibility=False)
    mine.write_text(mine.read_text().replace("200", "210"))
    assert protocol_to_dict(p)["sets"][0]["profile_sha256"] == before != _sha(mine)
    assert load_protocol(path, check_feasibility=False).sets[0].profile_sha256 == _sha(mine)


def test_an_installed_profiles_hash_is_its_module_file():
    """An entry-point (installed) profile: the module file its class is defined in."""
    from exoapp.profile.api import Profile
    from exoapp.profile.registry import _profiles_of

    class Here(Profile):
        name = "here"
        muscles = ("rectus_femoris",)

        def _force(self, state, p):
            return 100.0

    (prof,) = _profiles_of(Here, "entry point here = tests.session.test_profile_hash:Here")
    assert prof.source_sha256 == hashlib.sha256(open(__file__, "rb").read()).hexdigest()
