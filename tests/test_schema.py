"""The sweep-file JSON Schema: generated from the validator's own tables, the
shipped files pass it, and the schema and the validator agree on a table of
good and bad files (the validator keeps its one-line messages)."""
import json
import tomllib

import jsonschema
import pytest
from typer.testing import CliRunner

from quadsmc import QuadsmcError
from quadsmc.cli import app
from quadsmc.scenario.specs import PARAM_NAMES, SPECS
from quadsmc.study import catalog
from quadsmc.study.definition import SweepDef
from quadsmc.study.sampling import DISTRIBUTIONS
from quadsmc.study.schema import sweep_schema

SCHEMA = sweep_schema()
VALIDATOR = jsonschema.Draft202012Validator(SCHEMA)


def test_the_schema_is_a_valid_draft_2020_12_schema():
    jsonschema.Draft202012Validator.check_schema(SCHEMA)


def test_every_shipped_sweep_file_validates():
    for name in catalog.sweep_names():
        errors = list(VALIDATOR.iter_errors(catalog.read(name)))
        assert not errors, (name, [e.message for e in errors])


def test_the_schema_names_every_parameter_and_distribution():
    assert set(PARAM_NAMES) <= set(SCHEMA["properties"]["base"]["properties"])
    assert set(PARAM_NAMES) <= set(SCHEMA["properties"]["vary"]["properties"])
    kinds = {d["properties"]["dist"]["const"] for d in SCHEMA["$defs"]["distribution"]["oneOf"]}
    assert kinds == set(DISTRIBUTIONS)
    mode = SCHEMA["properties"]["base"]["properties"]["control.switching"]
    assert mode["anyOf"][0]["enum"] == list(SPECS["control.switching"].choices)


GOOD = 'name = "t"\nn = 3\n'
VARY = '[vary."dist.roll.amplitude"]\ndist = "uniform"\nlow = 0\nhigh = 1\n'
CASES = [  # (text, key the validator's message names, or None when both accept it)
    (GOOD + VARY, None),
    (GOOD + 'seed = 4\ndescription = "x"\n[base]\n"control.switching" = "tanh"\n"gain.*.L" = 3\n'
     + VARY, None),
    (GOOD + '[vary."control.kind"]\ndist = "grid"\nvalues = ["pid", "do_ntsmc"]\n', None),
    (GOOD + '[vary."gain.*.L"]\ndist = "grid"\nlow = 1\nhigh = 2\nnum = 3\n', None),
    (GOOD + '[vary."dist.*.phase"]\ndist = "normal"\nmean = 0\nstd = 1\nlow = -1\n', None),
    (GOOD + '[vary."dist.*.amplitude"]\ndist = "sobol"\nlow = 0\nhigh = 4\n', None),
    (GOOD + 'sede = 1\n' + VARY, "sede"),
    ('n = 3\n' + VARY, "name"),
    ('name = "t"\nn = 0\n' + VARY, "n"),
    ('name = "t"\nn = "five"\n' + VARY, "n"),
    (GOOD + '[vary."dist.roll.amplitude"]\ndist = "cauchy"\nlow = 0\nhigh = 1\n', "dist"),
    (GOOD + '[vary."dist.roll.amplitude"]\ndist = "uniform"\nlow = 0\n', "high"),
    (GOOD + '[vary."dist.roll.amplitude"]\ndist = "lhs"\nlow = 0\nhigh = 1\nstd = 2\n', "std"),
    (GOOD + '[vary."dist.roll.amplitud"]\ndist = "uniform"\nlow = 0\nhigh = 1\n',
     "dist.roll.amplitud"),
    (GOOD + '[base]\n"gain.roll.LL" = 2\n' + VARY, "gain.roll.LL"),
    (GOOD + '[base]\n"control.switching" = "sgn"\n' + VARY, "control.switching"),
    (GOOD + '[vary."gain.*.L"]\ndist = "grid"\nvalues = [1]\nnum = 3\n', "vary"),
    (GOOD, "vary"),
]


@pytest.mark.parametrize("text,key", CASES)
def test_the_schema_and_the_validator_agree(text, key, tmp_path):
    data = tomllib.loads(text)
    schema_ok = VALIDATOR.is_valid(data)
    f = tmp_path / "s.toml"
    f.write_text(text)
    try:
        SweepDef.from_toml(f)
        message = None
    except QuadsmcError as exc:
        message = str(exc)
    assert schema_ok == (key is None), (text, [e.message for e in VALIDATOR.iter_errors(data)])
    if key is None:
        assert message is None, message
    else:   # one line that names the key
        assert message is not None and "\n" not in message and key in message, message


def test_quadsweep_schema_prints_the_schema():
    r = CliRunner().invoke(app, ["schema"], catch_exceptions=False)
    assert r.exit_code == 0
    assert json.loads(r.output) == json.loads(json.dumps(SCHEMA))
