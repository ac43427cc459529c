"""globaldiff.config: where the configs live, and composing a group's option with Hydra."""

from __future__ import annotations

from hydra import initialize_config_dir
from hydra.core.global_hydra import GlobalHydra
from omegaconf import OmegaConf

from globaldiff.config import CONFIG_DIR, compose_group


def test_compose_group_gives_the_option_outside_hydra_and_leaves_no_state():
    GlobalHydra.instance().clear()
    for group, option in (("task", "vae"), ("task", "evaluator"), ("logger", "csv")):
        composed = compose_group(group, option)
        assert composed == OmegaConf.load(CONFIG_DIR / group / f"{option}.yaml")
    assert not GlobalHydra.instance().is_initialized()


def test_compose_group_inside_a_running_app_keeps_its_hydra_state():
    """Within an app (here: Hydra initialised on the package's tree, as globaldiff-train is),
    the option is composed there and the app's Hydra stays initialised."""
    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        assert compose_group("task", "vae").name == "vae"
        assert GlobalHydra.instance().is_initialized()
    GlobalHydra.instance().clear()
