"""Hostile profile files: each is refused at load or at check with one clear line; none
executes code or hangs."""

import pytest

from exoapp.cli import main
from exoapp.errors import ProfileError
from exoapp.profile import check_profile
from exoapp.profile.declarative import load_toml_profile

HEAD = '[profile]\nmuscle = "rectus_femoris"\nrom_deg = [-90, -45]\n'


def formula(f):
    return HEAD + "[force]\nformula = '''" + f + "'''\n"


# (id, file text, stage, words the one-line message must contain)
CASES = [
    ("import-call", formula("__import__('os').system('touch {canary}')"), "load",
     ["not allowed"]),
    ("import-stmt", formula("import os"), "load", ["syntax error", "'import'"]),
    ("exec", formula("exec('open(\"{canary}\", \"w\")')"), "load",
     ["function not allowed", "'exec'"]),
    ("eval", formula("eval('1')"), "load", ["function not allowed", "'eval'"]),
    ("open", formula("open('{canary}', 'w')"), "load", ["function not allowed", "'open'"]),
    ("dunder-chain", formula("().__class__.__bases__[0].__subclasses__()"), "load",
     ["attribute access"]),
    ("attribute", formula("knee.real"), "load", ["attribute access", "'.real'"]),
    ("builtins", formula("__builtins__"), "load", ["names starting with '_'"]),
    ("lambda", formula("(lambda: 1)()"), "load", ["named functions"]),
    ("string-mult", formula("'a' * 10 ** 9"), "load", ["strings"]),
    ("huge-power", formula("9 ** 9 ** 9"), "load", ["exponent too large"]),
    ("huge-power-var", formula("knee ** 1000000"), "load", ["exponent too large"]),
    ("huge-literal", formula("9" * 5000), "load", ["characters long"]),
    ("huge-int", formula("9" * 999), "load", ["number too large"]),
    ("huge-power-runtime", formula("10 ** (1000 * s)"), "check", ["exponent"]),
    ("overflow", formula("exp(1000 * s) + 200"), "check", ["overflow"]),
    ("nested", formula("(" * 500 + "1" + ")" * 500), "load", ["nested"]),
    ("long", formula("+".join(["s"] * 600)), "load", ["characters long"]),
    ("div-zero-angle", formula("200 / (knee + pi/2)"), "check", ["division by zero"]),
    ("div-zero-mid", formula("200 + 1 / (s - 0.5)"), "check", ["division by zero"]),
    ("div-zero-still", formula("200 / speed"), "check", ["division by zero"]),
    ("div-zero-const", formula("1 / 0"), "load", ["division by zero"]),
    ("nan-name", formula("nan"), "load", ["unknown name", "'nan'"]),
    ("nan-sqrt", formula("sqrt(knee)"), "check", ["math domain"]),
    ("nan-log", formula("log(s) + 200"), "check", ["math domain"]),
    ("nan-table", HEAD + "[force]\nknee_deg = [-90, -45]\nforce_N = [200, nan]\n", "load",
     ["finite"]),
    ("inf-rom", '[profile]\nmuscle = "rectus_femoris"\nrom_deg = [-inf, -45]\n'
     '[force]\nformula = "1"\n', "load", ["finite"]),
    ("nan-default", HEAD + '[parameters.p]\nunit = "N"\nrange = [0, 1]\ndefault = nan\n'
     '[force]\nformula = "p"\n', "load", ["finite"]),
    ("negative", formula("200 - 600 * s"), "check", ["muscles only pull"]),
    ("degrees-as-rad", '[profile]\nmuscle = "rectus_femoris"\nrom_rad = [-90, -45]\n'
     '[force]\nformula = "1"\n', "load", ["looks like degrees"]),
    ("table-degrees-as-rad", HEAD + "[force]\nknee_rad = [-90, -45]\nforce_N = [1, 2]\n",
     "load", ["looks like degrees"]),
    ("velocity-deg-as-rad", HEAD + "max_velocity_rad_s = 45\n[force]\nformula = '1'\n",
     "load", ["looks like deg/s"]),
    ("param-lbf", HEAD + '[parameters.p]\nunit = "lbf"\nrange = [0, 100]\ndefault = 45\n'
     '[force]\nformula = "p"\n', "load", ["not an SI unit"]),
    ("force-kN", HEAD + "[force]\nformula = '0.2'\nunit = 'kN'\n", "load", ["in N"]),
    ("force-kN-key", HEAD + "[force]\nforce_kN = 0.2\n", "load", ["unknown key"]),
    ("above-fmax", formula("1200"), "check", ["exceeds f_max"]),
    ("unknown-muscle", '[profile]\nmuscle = "rectus_femoralis"\nrom_deg = [-90, -45]\n'
     '[force]\nformula = "1"\n', "load", ["unknown muscle", "did you mean"]),
    ("toml-syntax", '[profile]\nmuscle = "rectus_femoris\n', "load", ["not valid TOML"]),
    ("toml-deep", "a = " + "[" * 50000 + "]" * 50000 + "\n", "load", ["nested too deeply"]),
    ("spaces-line", HEAD + '[force]\nformula = "1"\ndescription = """\n' + " " * 300000
     + '\n"""\n', "load", ["unknown key"]),
    ("big-file", HEAD + "# " + "x" * 1_100_000 + "\n[force]\nformula = '1'\n", "load",
     ["larger than 1 MB"]),
]


@pytest.mark.timeout(20)
@pytest.mark.parametrize("name, text, stage, needles", CASES, ids=[c[0] for c in CASES])
def test_hostile_file_refused(name, text, stage, needles, tmp_path, capsys):
    canary = tmp_path / "CANARY"
    path = tmp_path / f"{name}.toml"
    path.write_text(text.replace("{canary}", str(canary)), encoding="utf-8")
    if stage == "load":
        with pytest.raises(ProfileError) as ei:
            load_toml_profile(path)
        msg = str(ei.value)
    else:
        prof = load_toml_profile(path)
        rep = check_profile(prof, device=None, n_angles=9, n_speeds=1)
        assert not rep.ok
        assert all("\n" not in f.describe() for f in rep.failures)
        msg = next((f.describe() for f in rep.failures
                    if all(n in f.describe() for n in needles)), rep.failures[0].describe())
    assert "\n" not in msg and len(msg) < 600
    for n in needles:
        assert n in msg, msg
    rc = main(["profile", "check", str(path), "--angles", "9", "--speeds", "1"])
    err = capsys.readouterr().err
    assert rc == (2 if stage == "load" else 3)
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("exoapp: error: ")
    assert "Traceback" not in err and (str(path) in err or stage == "check")
    assert not canary.exists()
