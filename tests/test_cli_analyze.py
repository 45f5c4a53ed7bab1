"""``flutter analyze`` end to end: JSON contract, published reference numbers, input errors."""
import json
import os
import subprocess

import pytest
import yaml

from flutter_controller.cli.main import main

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _json(capsys, *argv):
    assert main(["analyze", *argv, "--json"]) == 0
    return json.loads(capsys.readouterr().out)["results"]


@pytest.fixture(scope="module")
def rom_all(tmp_path_factory):
    # One call for the whole Table-2 (the four flaps), shared by the tests below.
    out = tmp_path_factory.mktemp("cli")
    capture = subprocess.run([os.path.join(ROOT, "scripts", "flutter"), "analyze", "--flap", "all", "--json",
                              "--plot", str(out)], capture_output=True, text=True, timeout=600)
    assert capture.returncode == 0, capture.stderr
    return json.loads(capture.stdout)["results"], out


def test_pk_reproduces_karpel(capsys):
    (row,) = _json(capsys, "--method", "pk")
    assert row["flap"] == "plain" and row["method"] == "pk" and row["mach"] == 0.0
    assert row["flutter_speed_reduced"] == pytest.approx(3.017, rel=2e-3)
    assert row["flutter_frequency_ratio"] == pytest.approx(0.706, rel=2e-3)
    assert row["flutter_speed"] == pytest.approx(row["flutter_speed_reduced"] / 40 ** 0.5, rel=1e-12)
    assert "rom" not in row


def test_table_2_from_one_command(rom_all, capsys):
    rows, out = rom_all
    assert [r["flap"] for r in rows] == ["plain", "morph2", "morph3", "morph4"]
    for r in rows:
        assert r["method"] == "rom" and r["unstable_mode"] in ("plunge", "pitch", "flap")
        assert set(r["rom"]) == {"na", "nb", "validation_nrmse"}
        assert max(r["rom"]["validation_nrmse"]) < 0.01
    (pk,) = _json(capsys, "--method", "pk")
    plain = rows[0]
    assert plain["flutter_speed_reduced"] == pytest.approx(pk["flutter_speed_reduced"], rel=0.01)
    assert plain["flutter_frequency_ratio"] == pytest.approx(pk["flutter_frequency_ratio"], rel=0.01)
    assert [path.name for path in out.iterdir()] == ["root_locus_rom_all_mach0_vortex.png"]
    assert (out / "root_locus_rom_all_mach0_vortex.png").stat().st_size > 10_000


def test_readable_table(capsys):
    assert main(["analyze", "--method", "pk"]) == 0
    text = capsys.readouterr().out
    assert "U_f/(b w_a)" in text and "plain" in text and "3.01" in text


@pytest.mark.parametrize("argv,fragment", [
    (["--mach", "0.95"], "outside the range [0, 0.7] of the aerodynamic source 'vortex'"),
    (["--mach", "fast"], "--mach must be a number"),
    (["--preset", "nope"], "unknown preset 'nope'"),
    (["--flap", "wing"], "unknown flap kind"),
    (["--method", "pk", "--mach", "0.3"], "--method pk is incompressible"),
    (["--method", "pk", "--flap", "all"], "plain flap only"),
])
def test_bad_arguments_exit_2_with_one_line(capsys, argv, fragment):
    assert main(["analyze", *argv]) == 2
    err = capsys.readouterr().err
    assert fragment in err and err.count("\n") == 1


def test_bad_parameter_file_through_the_script(tmp_path):
    path = tmp_path / "section.yaml"
    structure = yaml.safe_load(open(os.path.join(ROOT, "src/flutter_sim/flutter_sim/presets/karpel1981.yaml")))
    structure["structure"]["mu"] = -1.0
    path.write_text(yaml.safe_dump(structure))
    capture = subprocess.run([os.path.join(ROOT, "scripts", "flutter"), "analyze", "--params", str(path)],
                             capture_output=True, text=True, timeout=120)
    assert capture.returncode == 2
    assert "structure.mu must be positive" in capture.stderr
    assert "Traceback" not in capture.stderr and capture.stderr.count("\n") == 1
