"""Body weight end to end: given weight is realised by the body, bad weights, measure's mass (shipped models)."""

from __future__ import annotations

import json

import pytest

from bodysize_addon.assets import default_model_path
from bodysize_addon.cli import main
from bodysize_addon.generate import Generator
from bodysize_addon.keys import KEYS
from bodysize_addon.meshio import write_mesh
from bodysize_addon.volume import body_volume, density


@pytest.fixture(scope="module", autouse=True)
def shipped_models():
    for sex in ("female", "male"):
        if not default_model_path(sex).is_file():
            pytest.fail(f"{default_model_path(sex)} missing: run `make model` (make test does)")


@pytest.fixture(scope="module")
def male():
    return Generator("male")


@pytest.mark.parametrize(
    "given",
    [
        {"stature": 1780.0, "weight": 95.0},  # a heavy man: the prediction alone lands near, refinement hits it
        {"stature": 1700.0, "chest_girth": 1000.0, "waist_girth": 860.0, "hip_girth": 990.0, "weight": 70.0},
    ],
)
def test_a_given_weight_is_realised_and_the_lengths_still_hit(male, given):
    body = male.generate(given)
    mass = density("male", body.measured) * body_volume(body.vertices)  # its own waist/hip ratio
    assert body.measured["weight"] == pytest.approx(mass, rel=1e-9)
    assert abs(mass - given["weight"]) <= 0.01 * given["weight"], mass  # within 1 %
    for k in given:
        if k != "weight":
            assert abs(body.measured[k] - given[k]) < 2.0, (k, body.measured[k])
    rep = body.report()["measurements"]["weight"]
    assert rep["source"] == "input" and rep["sd"] == 0 and rep["target"] == given["weight"]
    assert rep["measured"] == pytest.approx(mass, abs=0.01) and rep["error"] == pytest.approx(
        mass - given["weight"], abs=0.02
    )


def test_a_body_is_weighed_with_the_density_of_its_own_waist_for_its_hips():
    """With a steep slope (-400 kg/m^3 per unit of waist/hip) a given weight is still hit, and the
    body's mass is the density at its measured ratio: a thick-waisted man is lighter per litre."""
    from bodysize_addon.volume import Density

    d = Density(1020.0, -400.0)
    gen = Generator("male", density=d)
    thick = gen.generate({"stature": 1750.0, "waist_girth": 1050.0, "hip_girth": 1000.0, "weight": 90.0})
    ratio = thick.measured["waist_girth"] / thick.measured["hip_girth"]
    assert ratio > 1.0
    rho = d.at(thick.measured)
    assert rho == pytest.approx(1020.0 - 400.0 * (ratio - 0.9)) and rho < 980.0
    assert thick.measured["weight"] == pytest.approx(rho * body_volume(thick.vertices), rel=1e-9)
    assert abs(thick.measured["weight"] - 90.0) <= 0.9  # within 1 %
    for k in ("stature", "waist_girth", "hip_girth"):
        assert abs(thick.measured[k] - thick.targets[k]) < 2.0, k


def test_weight_changes_the_body_where_a_person_would(male):
    light = male.generate({"stature": 1780.0, "weight": 65.0})
    heavy = male.generate({"stature": 1780.0, "weight": 105.0})
    assert abs(light.measured["stature"] - heavy.measured["stature"]) < 2.0
    assert heavy.measured["waist_girth"] - light.measured["waist_girth"] > 150  # ANSUR: ~+6 mm per kg
    assert heavy.measured["weight"] - light.measured["weight"] == pytest.approx(40.0, abs=0.8)


def _cli(*argv):
    return main(list(argv))


def test_cli_generate_with_weight_and_its_report(tmp_path, capsys):
    given = tmp_path / "given.json"
    given.write_text(json.dumps({"stature": 1650, "weight": 72.5, "sex": "female"}))
    out, rep = tmp_path / "b.obj", tmp_path / "r.json"
    assert (
        _cli("generate", "--sex", "female", "--measurements", str(given), "--out", str(out), "--report", str(rep)) == 0
    )
    w = json.loads(rep.read_text())["measurements"]["weight"]
    assert set(w) == {"target", "source", "sd", "measured", "error", "refined"}
    assert w["target"] == 72.5 and w["source"] == "input" and abs(w["error"]) <= 0.725
    assert "mass 7" in capsys.readouterr().err
    # measure prints the body's mass (kg) and volume; --json has both
    assert _cli("measure", str(out), "--sex", "female", "--json") == 0
    data = json.loads(capsys.readouterr().out)
    assert abs(data["weight"] - 72.5) <= 0.725 and data["volume_l"] == pytest.approx(
        1000 * data["weight"] / density("female", data),
        abs=0.02,  # at the body's own waist/hip
    )
    assert _cli("measure", str(out)) == 0
    text = capsys.readouterr().out
    assert text.count("\nweight ") == 2 and " kg (female density " in text and " L\n" in text


@pytest.mark.parametrize(
    "value, says",
    [
        ("0", "weight: 0 kg must be positive"),
        ("-5", "weight: -5 kg must be positive"),
        ("nan", "weight: 'nan' is not a finite number"),
        ("1e6", "weight: 1e+06 kg is outside the physical range 25-300 kg"),
        ("heavy", "weight: 'heavy' is not a number (kilograms)"),
    ],
)
def test_cli_bad_weight_is_one_line_and_writes_nothing(tmp_path, capsys, value, says):
    out = tmp_path / "b.obj"
    assert (
        _cli(
            "generate",
            "--sex",
            "male",
            "--set",
            "stature=1700",
            "--set",
            f"weight={value}",
            "--out",
            str(out),
            "--report",
            str(tmp_path / "r.json"),
        )
        == 2
    )
    err = capsys.readouterr().err
    assert err == f"error: {says}\n"
    assert list(tmp_path.iterdir()) == []


def test_bad_weight_in_a_measurement_file(tmp_path, capsys):
    f = tmp_path / "m.json"
    f.write_text(json.dumps({"stature": 1700, "weight": "heavy"}))
    assert _cli("generate", "--sex", "male", "--measurements", str(f), "--out", str(tmp_path / "b.obj")) == 2
    # the input layer names the file first
    assert capsys.readouterr().err == f"error: {f}: weight: 'heavy' is not a number (kilograms)\n"


def test_weight_without_a_density_is_refused(tmp_path):
    from bodysize_addon.errors import BodysizeError

    gen = Generator("female", density=None)
    body = gen.generate({"stature": 1650.0}, refine=False)
    assert "weight" not in body.measured and list(body.report()["measurements"]) == list(KEYS)
    with pytest.raises(BodysizeError, match="no body density"):
        gen.generate({"stature": 1650.0, "weight": 60.0})
    write_mesh(tmp_path / "x.obj", body.vertices)  # the body itself is fine


def test_batch_csv_takes_weight_with_the_same_one_line_errors(tmp_path):
    from bodysize_addon.batch import read_batch_csv

    f = tmp_path / "people.csv"
    f.write_text("id,sex,stature,weight\na,male,1780,95\nb,female,1650,heavy\nc,female,1650,1e6\n")
    good, heavy, huge = read_batch_csv(f)
    assert good.error == "" and good.given == {"stature": 1780.0, "weight": 95.0}
    assert heavy.error == "weight: 'heavy' is not a number (kilograms)" and heavy.given == {}
    assert huge.error == "weight: 1e+06 kg is outside the physical range 25-300 kg"


def test_a_missed_given_weight_is_named_in_the_warnings():
    from bodysize_addon.generate import GeneratedBody, miss_warnings

    def body(measured_kg):
        return GeneratedBody(
            vertices=None,
            targets={"stature": 1700.0, "weight": 80.0},
            sd={"stature": 0.0, "weight": 0.0},
            source={"stature": "input", "weight": "input"},
            measured={"stature": 1700.5, "weight": measured_kg},
            refined={},
            plausibility=None,
        )

    assert miss_warnings(body(80.7)) == []  # within 1 % of 80 kg
    assert miss_warnings(body(81.2)) == ["weight missed by +1.2 kg (80 asked, 81.2 on the body)"]


def test_a_back_length_shorter_than_the_drop_is_named_as_such():
    from bodysize_addon.generate import GeneratedBody, miss_warnings

    def body(asked_back):
        keys = ("cervicale_height", "waist_height", "waist_back_length")
        return GeneratedBody(
            vertices=None,
            targets=dict(zip(keys, (1400.0, 1000.0, asked_back))),
            sd=dict.fromkeys(keys, 0.0),
            source=dict.fromkeys(keys, "input"),
            measured=dict(zip(keys, (1400.0, 1000.0, 410.0))),
            refined={},
            plausibility=None,
        )

    assert miss_warnings(body(390.0)) == [
        "waist_back_length missed by +20.0 mm (390 asked, 410.0 on the body; "
        "no tape down the back is shorter than cervicale_height - waist_height, 400)"
    ]
    # a reachable back length missed is only named
    assert miss_warnings(body(430.0)) == ["waist_back_length missed by -20.0 mm (430 asked, 410.0 on the body)"]


def test_refinement_weighs_the_body_exactly_with_few_exact_masses(template):
    """Refinement's mass is a linear model re-made at its solution until the exact mass there agrees
    within MASS_MODEL_TOL_KG.  One refine call, 8 kg onto the template while holding its stature,
    chest and waist: the same body as with the exact mass at every evaluation (63.641 kg, 0.19 kg
    short, the term's trade of 0.1 kg against 1 mm; generate's next pass closes it), and the exact
    volume (every vertex moved) is computed a few times per round, not at each evaluation."""
    from bodysize_addon.measure import measure
    from bodysize_addon.refine import refine

    x = template.vertices
    rho = density("male")
    start = rho * body_volume(x)
    held = {k: v for k, v in measure(x).items() if k in ("stature", "chest_girth", "waist_girth")}
    info = {}
    out = refine(x, {**held, "weight": start + 8.0}, density=rho, info=info)
    assert rho * body_volume(out) == pytest.approx(start + 8.0, abs=0.25)
    after = measure(out)
    assert max(abs(after[k] - v) for k, v in held.items()) < 1.5
    assert info["mass_evals"] <= 3 * info["rounds"] + 1 and info["mass_evals"] < info["nfev"]


def test_a_gauss_newton_start_moves_mass_and_tapes_together(template, monkeypatch):
    """With a weight target, the Gauss-Newton start is taken from the start body with the mass
    model made there (not after an inflation onto the mass): the same body in fewer least-squares
    evaluations than the plain trust region (8 kg onto the template, stature, chest, waist held)."""
    import bodysize_addon.refine as refine_module
    from bodysize_addon.measure import measure

    x = template.vertices
    rho = density("male")
    held = {k: v for k, v in measure(x).items() if k in ("stature", "chest_girth", "waist_girth")}
    targets = {**held, "weight": rho * body_volume(x) + 8.0}
    runs = {}
    for on in (False, True):
        monkeypatch.setattr(refine_module, "GAUSS_NEWTON_START", on)
        info = {}
        out = refine_module.refine(x, targets, density=rho, info=info)
        runs[on] = (rho * body_volume(out), measure(out), info["nfev"])
    (plain_kg, plain_m, plain_nfev), (kg, m, nfev) = runs[False], runs[True]
    assert kg == pytest.approx(plain_kg, abs=0.01)
    assert max(abs(m[k] - plain_m[k]) for k in held) < 0.01
    assert nfev < plain_nfev, (nfev, plain_nfev)
