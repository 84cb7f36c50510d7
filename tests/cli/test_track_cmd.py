"""``exoapp track``: the reference stays within the device's force limit."""

from __future__ import annotations

import json

import pytest

from exoapp.cli import main


def test_the_default_reference_keeps_to_the_device_force_limit(capsys):
    # thesis_rig: 0.8 x its 343 N supply force is 275 N, beyond its 222 N load-cell limit:
    # the run faulted (exit 3, force_limit 222.2 beyond +-222.0)
    rc = main(["track", "--device", "thesis_rig", "--duration", "3.5", "--json"])
    out = capsys.readouterr().out
    res = json.loads(out)
    assert rc == 0 and res["fault"] is None, out
    assert res["high_N"] <= 0.9 * 222.0 + 1e-6 and res["low_N"] == pytest.approx(0.2 * 343.2,
                                                                                   abs=0.1)
    assert "lowered" in res["note"] and "222 N" in res["note"]
    rc = main(["track", "--device", "thesis_rig", "--duration", "3.5"])
    out = capsys.readouterr().out
    assert rc == 0 and out.startswith("note: reference high end lowered"), out
    assert "SAFETY FAULT" not in out
    # where the limit is not in the way, the default is 0.2-0.8 x supply and no note
    rc = main(["track", "--duration", "3.5", "--json"])
    res = json.loads(capsys.readouterr().out)
    assert rc == 0 and res["note"] is None and (res["low"], res["high"]) == (0.2, 0.8)


@pytest.mark.parametrize("argv, needle", [
    (["--high", "0.8"], "reference high end 0.8 x supply"),
    (["--low", "0.7", "--high", "0.9"], "reference high end 0.9"),
])
def test_a_given_reference_beyond_the_force_limit_is_refused_before_anything_moves(
        capsys, monkeypatch, argv, needle):
    import exoapp.control.tracking as tracking

    def no_backend(*a, **k):
        raise AssertionError("a backend was opened")
    monkeypatch.setattr(tracking, "open_backend", no_backend)
    assert main(["track", "--device", "thesis_rig", *argv]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1, err
    assert needle in err and "force limit 222 N" in err and "--high" in err, err
