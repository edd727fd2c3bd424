import pytest

from benchmark.floor.errors import UnknownNameError
from envs import TASKS, get_task
from methods import METHODS, get_method


def test_packages_register_their_plugins_on_import():
    assert "reach" in TASKS
    assert "random" in METHODS


def test_unknown_names_suggest_the_closest():
    with pytest.raises(UnknownNameError, match="did you mean 'random'"):
        get_method("randm")
    with pytest.raises(UnknownNameError, match="did you mean 'reach'"):
        get_task("rech")


@pytest.mark.parametrize("name", METHODS.names())
def test_every_method_has_a_summary_and_frozen_config(name):
    cls = METHODS.get(name)
    assert cls.summary()
    assert cls.Config.__dataclass_params__.frozen
