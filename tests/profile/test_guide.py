"""docs/profiles.md: the worked example, written only from the guide, loads, checks,
previews and runs in a dry-run session; the guide's Python example works too."""

import re
from pathlib import Path

import pytest

from exoapp.cli import main
from exoapp.profile import ProfileState, load_profile
from exoapp.profile.registry import ENV_VAR

GUIDE = (Path(__file__).parents[2] / "docs" / "profiles.md").read_text(encoding="utf-8")


def blocks(lang):
    return re.findall(rf"```{lang}\n(.*?)```", GUIDE, re.S)


@pytest.fixture
def guide_dir(tmp_path, monkeypatch):
    m = re.search(r"<!-- guide-example: (\S+) -->\n```toml\n(.*?)```", GUIDE, re.S)
    assert m, "the guide's worked example is marked with <!-- guide-example: FILE -->"
    (tmp_path / m.group(1)).write_text(m.group(2), encoding="utf-8")
    monkeypatch.setenv(ENV_VAR, str(tmp_path))
    return tmp_path


def test_worked_example_loads_checks_previews(guide_dir, capsys):
    p = load_profile("rf_late_extension")
    assert p.origin == str(guide_dir / "rf_late_extension.toml")
    f = lambda deg, rep=0: p.desired(ProfileState(deg * 3.141592653589793 / 180,  # noqa
                                                  repetition=rep)).force_N
    assert f(-90) == pytest.approx(250) and f(-45) == pytest.approx(450)
    assert f(-45, rep=5) == pytest.approx(405)
    assert main(["profile", "show", "rf_late_extension"]) == 0
    assert main(["profile", "check", "rf_late_extension"]) == 0
    assert capsys.readouterr().out.strip().endswith("OK")
    assert main(["profile", "check", "rf_late_extension", "--param", "high_N=550"]) == 0
    assert main(["profile", "check", "rf_late_extension", "--param", "high_N=900"]) == 2
    assert main(["profile", "check", "rf_late_extension", "--device", "thesis_rig",
                 "--angles", "5", "--speeds", "1"]) == 3
    png = guide_dir / "late.png"
    assert main(["profile", "preview", "rf_late_extension", "--plot", str(png)]) == 0
    assert png.stat().st_size > 10_000
    assert main(["profile", "preview", "rf_late_extension", "--rep", "5"]) == 0


def test_dry_run_snippet_from_the_guide(guide_dir, capsys):
    snippet = next(b for b in blocks("python") if "dry_run" in b)
    ns = {}
    exec(compile(snippet, "docs/profiles.md", "exec"), ns)  # the guide's own code
    run = ns["run"]
    assert run.report.ok and run.profile == "rf_late_extension"
    assert max(run.desired_N) == pytest.approx(450, abs=1)
    assert set(run.set_index) == {0, 1, 2} and set(run.repetition) == set(range(10))
    assert min(run.cylinder_force_N) < 0
    assert "passes its check" in capsys.readouterr().out


def test_python_example_from_the_guide():
    snippet = next(b for b in blocks("python") if "class Ramp" in b)
    ns = {}
    exec(compile(snippet, "docs/profiles.md", "exec"), ns)
    ramp = ns["Ramp"]()
    assert ramp.desired(ProfileState(-3.141592653589793 / 4)).force_N == pytest.approx(500)
    from exoapp.profile import check_profile
    assert check_profile(ramp).ok


def test_template_from_new_passes(tmp_path, capsys):
    assert main(["profile", "new", "from_template", "--dir", str(tmp_path)]) == 0
    assert main(["profile", "check", str(tmp_path / "from_template.toml")]) == 0
