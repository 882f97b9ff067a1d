"""Every command's bad-argument path: exit status 2, one clear message, no traceback, and
nothing the user had overwritten."""
import pytest

from pam_app.cli import PARSERS, build_parser, main


def run_cli(args, capsys):
    """``main(args)`` -> (status, stderr); argparse's own refusals exit through SystemExit."""
    try:
        rc = main(args)
    except SystemExit as e:
        rc = e.code
    return rc, capsys.readouterr().err


BAD = {
    "params": [(["params", "--params", "{missing}"], "cannot read parameter file"),
               (["params", "--preset", "nope"], "invalid choice")],
    "simulate": [(["simulate", "--method", "rk4", "--dt", "0.00015"], "whole multiple"),
                 (["simulate", "--dt", "0"], "must be positive"),
                 (["simulate", "--duration", "nan"], "not a finite number"),
                 (["simulate", "--t-open", "-1"], "must be >= 0"),
                 (["simulate", "--p1-kpa", "5000"], "not a gauge pressure"),
                 (["simulate", "--theta-deg", "1000"], "contraction"),
                 (["simulate", "--valve-file", "{missing}"], "file not found")],
    "reproduce": [(["reproduce", "--out", "{mine}"], "did not write")],
    "calibrate": [(["calibrate", "--table", "{missing}"], "file not found"),
                  (["calibrate", "--out", "{existing}"], "exists")],
    "identify": [(["identify", "--starts", "0"], "must be an integer >= 1"),
                 (["identify", "--decimate", "0"], "must be an integer >= 1"),
                 (["identify", "--steady", "{missing}"], "file not found"),
                 (["identify", "--free", "foo", "--out", "{new}"], "unknown parameter"),
                 (["identify", "--out", "{existing}"], "exists")],
    "predict": [(["predict", "--out", "{new}"], "exactly one of"),
                (["predict", "--steady", "{missing}", "--out", "{new}"], "file not found")],
    "schedule": [(["schedule", "--target-deg", "1000"], "outside the arm's range"),
                 (["schedule", "--target-deg", "-10", "--dt", "0"], "must be positive"),
                 (["schedule", "--target-deg", "-10", "--min-dwell", "0"], ">= 1"),
                 (["schedule"], "--target-deg is required")],
    "mpc": [(["mpc", "--reference=-10", "--dt", "0"], "must be positive"),
            (["mpc", "--reference=abc"], "expected degrees"),
            (["mpc", "--reference=-10", "--noise-deg", "-1"], "must be >= 0"),
            (["mpc", "--reference=-100"], "outside the arm's range"),
            (["mpc", "--reference=-10", "--plant-params", "{missing}"], "cannot read")],
    "diagnose": [(["diagnose", "{missing}", "--json", "{new}"], "file not found"),
                 (["diagnose", "{missing}", "--json", "{new}", "--jobs", "0"], ">= 1"),
                 (["diagnose", "{missing}", "--json", "{new}", "--effects", "warp"], "")],
    "synth": [(["synth", "--out", "{new}", "--effect", "dead_volume=-1"], "physical range"),
              (["synth", "--out", "{new}", "--effect", "polytropic=3"], "physical range"),
              (["synth", "--out", "{new}", "--effect", "valve_delay=-0.1"], "physical range"),
              (["synth", "--out", "{new}", "--effect", "warp=1"], "unknown effect"),
              (["synth", "--out", "{new}", "--dt", "0"], "must be positive"),
              (["synth", "--out", "{new}", "--noise-kpa", "-1"], "must be >= 0"),
              (["synth", "--out", "{existing}"], "exists")],
    "export-fmu": [(["export-fmu", "--out", "{existing}"], "exists"),
                   (["export-fmu", "--out", "{new}", "--cs-step", "0"], "must be positive"),
                   (["export-fmu", "--out", "{new}", "--kind", "all"], "invalid choice")],
    "export-c": [(["export-c", "--out", "{new}", "--substeps", "0"], ">= 1"),
                 (["export-c", "--out", "{mine}"], "")],
    "fleet": [(["fleet", "{missing}", "--out", "{new}"], "file not found"),
              (["fleet", "{existing}", "--out", "{new}"], "missing column"),
              (["fleet", "{missing}", "--out", "{new}", "--workers", "0"], ">= 1"),
              (["fleet", "{missing}", "--out", "{new}", "--job", "fit"], "invalid choice"),
              (["fleet", "--report", "{mine}"], "no results/ folder")],
    "synth-fleet": [(["synth-fleet", "--out", "{mine}"], "not empty"),
                    (["synth-fleet", "--out", "{new}", "--days", "2"], ">= 3")],
}


def test_every_command_has_bad_argument_cases():
    sub = build_parser()._subparsers._group_actions[0]
    assert set(sub.choices) == set(BAD) and len(PARSERS) == len(BAD)


@pytest.mark.parametrize("args, fragment",
                         [case for cases in BAD.values() for case in cases],
                         ids=[" ".join(a[:3]) for cases in BAD.values() for a, _ in cases])
def test_bad_arguments_give_a_clear_error(tmp_path, capsys, args, fragment):
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("mine")
    existing = tmp_path / "existing.json"
    existing.write_text("keep")
    subst = {"{missing}": str(tmp_path / "missing.csv"), "{mine}": str(mine),
             "{existing}": str(existing), "{new}": str(tmp_path / "new.out")}
    args = [subst.get(a, a) for a in args]
    rc, err = run_cli(args, capsys)
    assert rc == 2, err
    assert "Traceback" not in err and fragment in err
    assert err.strip().splitlines()[-1].startswith(("pam: error:", "usage:", "pam "))
    assert existing.read_text() == "keep" and (mine / "notes.txt").read_text() == "mine"
    assert not (tmp_path / "new.out").exists()
