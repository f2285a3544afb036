"""The figures' words: units where declared (never "[1]"), the options a run was changed by in its title,
disturbance instants."""
from hosmc.api import with_changes
from hosmc.cli import CLI_NAMES
from hosmc.config.scenario import load_scenario
from hosmc.studies.plots import axis_label, disturbance_instants, overrides_text


def test_an_axis_without_a_unit_has_no_brackets():
    assert axis_label("u", "") == "u" and axis_label("theta", "rad") == "theta [rad]"


def test_a_title_names_what_the_command_line_set():
    base = load_scenario("T1_arbfnn")
    assert overrides_text(base) == ""
    changed = with_changes(base, {"controller.k_2": 300.0, "plant.theta_0_rad": 0.2}, names=CLI_NAMES,
                           where="(command line)")
    assert overrides_text(changed) == "; set controller.k_2 = 300.0, plant.theta_0_rad = 0.2"


def test_the_disturbance_instants_of_a_scenario():
    assert disturbance_instants(load_scenario("T1_arbfnn")) == [(2.5, "disturbance on plant.tau_d")]
