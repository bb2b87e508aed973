"""Every controller of the registry refuses unknown and out-of-range options, from Python and the CLI."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from mpc_acc import ControllerConfig, OptionError, ParameterError, load_scenario, make_controller, simulate
from mpc_acc.cli import main
from mpc_acc.controllers import controller_names, options_class

ALL = controller_names()

# One option per controller whose change must change the run (leader_brake, 20 s): the
# MPCs' jerk weight, and a gain of each driver model.
CHANGES = {"mpc-qp": ("w_u", 2.0), "mpc-nlp": ("w_u", 2.0), "minjerk": ("regulation_time", 1.0),
           "gm": ("c", 0.5), "helly": ("c1", 0.3), "idm": ("T", 2.0)}


@pytest.mark.parametrize("name", ALL)
@pytest.mark.parametrize("bad", [{"no_such": 1}, {"banded": 0.5}])
def test_python_api_refuses(name, bad):
    with pytest.raises(OptionError) as exc:
        make_controller(name, ControllerConfig(options=bad))
    assert isinstance(exc.value, ParameterError)
    key = next(iter(bad))
    assert f"controller.options.{key}" in str(exc.value) and "\n" not in str(exc.value)


@pytest.mark.parametrize("name", ALL)
@pytest.mark.parametrize("item", ["no_such=1", "banded=0.5"])
def test_cli_refuses_in_one_line(name, item, capsys):
    rc = main(["simulate", "leader_brake", "--controller", name, "--set", f"controller.options.{item}", "--json"])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and f"controller.options.{item.split('=')[0]}" in err
    assert "Traceback" not in err


@pytest.mark.parametrize("name", ALL)
def test_every_option_is_typed_and_documented(name):
    cls = options_class(name)
    assert dataclasses.is_dataclass(cls) and cls.__dataclass_params__.frozen  # type: ignore[attr-defined]
    rows = cls.describe()
    assert rows, f"{name} has no options"
    for opt, kind, default, allowed, doc in rows:
        assert doc, f"{name}.{opt} has no docstring"
        # the default itself passes the check, and comes back unchanged
        assert cls.check(opt, default, name) == default, (name, opt, kind, allowed)


@pytest.mark.parametrize("name", ALL)
def test_an_option_changes_the_run(name):
    key, value = CHANGES[name]
    base = simulate(load_scenario("leader_brake", ["simulation.duration=20", f"controller.name={name}"]))
    changed = simulate(load_scenario("leader_brake", ["simulation.duration=20", f"controller.name={name}",
                                                      f"controller.options.{key}={value}"]))
    assert base.t.size != changed.t.size or not np.array_equal(base.gap, changed.gap)


def test_scenario_file_options(tmp_path):
    src = load_scenario("leader_brake").source
    assert src is not None
    text = open(src.split(" (with")[0], encoding="utf-8").read()
    f = tmp_path / "s.toml"
    f.write_text(text + '\n[controller.options]\nw_u = 2.0\n', encoding="utf-8")
    assert load_scenario(f).config.options["w_u"] == 2.0
    f.write_text(text + '\n[controller.options]\nw_u = -2.0\n', encoding="utf-8")
    with pytest.raises(OptionError) as exc:
        load_scenario(f)
    msg = str(exc.value)
    assert str(f) in msg and "controller.options.w_u" in msg and "-2.0" in msg
