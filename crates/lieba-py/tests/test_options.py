"""The options are defined once, in Rust: Python's keywords, the type stub
and the CLI's flags are checked against that one definition."""
import ast
import pathlib
import subprocess

import pytest

import lieba

STUB = pathlib.Path(lieba.__file__).with_name("__init__.pyi")
NOT_OPTIONS = {"problem", "callback", "report"}


def stub_keywords():
    tree = ast.parse(STUB.read_text())
    (fn,) = [n for n in tree.body if isinstance(n, ast.FunctionDef) and n.name == "solve"]
    names = [a.arg for a in fn.args.args + fn.args.kwonlyargs]
    return [n for n in names if n not in NOT_OPTIONS]


def test_stub_lists_exactly_the_options_in_their_order():
    assert stub_keywords() == [name for name, *_ in lieba.option_specs()]


def typed(kind, default):
    """The default as Python would pass it."""
    if kind == "switch":
        return default == "true"
    if kind == "count":
        return int(default)
    if kind == "number":
        return float(default)
    return default


def test_every_option_is_accepted_with_its_default():
    problem = tiny()
    base = lieba.solve(problem, threads=1).summary
    for name, kind, default, _ in lieba.option_specs():
        if name == "threads":
            continue  # 0 = all cores; the others run on one thread
        again = lieba.solve(problem, threads=1, **{name: typed(kind, default)}).summary
        assert again.final_cost_px2 == base.final_cost_px2, name
        assert again.iterations == base.iterations, name


@pytest.mark.parametrize("kwargs, words", [
    ({"speed": 1}, "unknown option 'speed'"),
    ({"threads": -1}, "threads '-1': expected an integer ≥ 0"),
    ({"threads": 1.5}, "threads '1.5': expected an integer ≥ 0"),
    ({"gauge_axis": "w"}, "gauge_axis 'w': expected auto, x, y, z or none"),
    ({"epsilon": float("nan")}, "epsilon 'NaN': expected a finite number ≥ 0"),
    ({"linear_solver": 3}, "linear_solver '3': expected a string"),
    ({"exact_hessian": True, "loss": "huber:1"}, "options exact_hessian and loss"),
    ({"f0": [1]}, "f0 [1]: expected a bool, a number, a string or None"),
    ({"refine": "focal"}, "refine applies to COLMAP models"),
    ({"constant_images": [1, 2]}, "constant_images applies to COLMAP models"),
    ({"refine": "focus"}, "refine 'focus': expected auto, none or a comma-separated list"),
])
def test_bad_options_name_themselves(kwargs, words):
    with pytest.raises(ValueError) as info:
        lieba.solve(tiny(), **kwargs)
    assert words in str(info.value)


def test_none_is_the_default():
    a = lieba.solve(tiny(), threads=1, loss=None, gauge_axis=None).summary
    b = lieba.solve(tiny(), threads=1).summary
    assert a.to_dict()["loss"] == "none" and a.final_cost_px2 == b.final_cost_px2


def tiny():
    root = pathlib.Path(__file__).resolve().parents[3]
    return lieba.read_bal(root / "data" / "bal" / "dubrovnik-3-7-pre.txt")
