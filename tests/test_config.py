"""Config loading: YAML numbers, extends, and one clean error per class of bad input."""
import pytest

from conftest import CONFIGS, config_data, variant
from hysteresis_ocp.config import ConfigError, load_config, validate_config
from hysteresis_ocp.config.loader import deep_merge


def test_packaged_default_loads_with_yaml12_floats():
    cfg = load_config("oty77.yaml")
    assert cfg.material.tau_s == 1.15e-4 and cfg.material.M_R_A_per_m == 190e3
    assert cfg.rig.dac.bits == 16 and isinstance(cfg.rig.dac.bits, int)


def test_extends_merges_sections():
    rod = load_config(CONFIGS / "oty77-rod.yaml")
    base = load_config(CONFIGS / "oty77.yaml")
    assert rod.structure.model == "rod" and rod.structure.lumped == base.structure.lumped
    assert rod.material == base.material and rod.force.a1_N_per_A_m != base.force.a1_N_per_A_m


def bad(**sections):
    with pytest.raises(ConfigError) as e:
        validate_config(deep_merge(config_data(), sections), "c.yaml")
    msg = str(e.value)
    assert "\n" not in msg and msg.startswith("c.yaml: ")
    return msg


def test_rod_modes_beyond_the_mesh_are_refused():
    data = deep_merge(config_data("oty77-rod.yaml"), {"structure": {"rod": {"modes": 20}}})
    with pytest.raises(ConfigError) as e:
        validate_config(data, "c.yaml")
    msg = str(e.value)
    assert msg.startswith("c.yaml: structure.rod") and "modes must be below n_elements (20)" in msg


def test_unknown_key_is_named():
    assert bad(coil={"resistence_ohm": 3.7}) == ("c.yaml: coil.resistence_ohm: unknown key "
                                                 "(did you mean resistance_ohm?)")
    assert bad(coil={"colour": 3.7}) == "c.yaml: coil.colour: unknown key"     # nothing near


def test_a_misspelt_key_is_named_with_the_key_it_misses_once():
    data = config_data()
    data["coil"]["resistence_ohm"] = data["coil"].pop("resistance_ohm")
    with pytest.raises(ConfigError, match=r"^c\.yaml: coil\.resistence_ohm: unknown key "
                                          r"\(did you mean resistance_ohm\?\)$"):
        validate_config(data, "c.yaml")


def test_every_problem_is_listed_on_one_line():
    data = config_data()
    data["coil"]["resistance_ohm"] = -1.0
    data["rig"]["dac"]["bits"] = 0
    data["ocp"] = {"hesian": "exact"}
    with pytest.raises(ConfigError) as e:
        validate_config(data, "c.yaml")
    msg = str(e.value)
    assert "\n" not in msg and msg.startswith("c.yaml: ocp.hesian: unknown key (did you mean hessian?)")
    assert "coil.resistance_ohm: " in msg and "rig.dac.bits: " in msg and msg.count(";") == 2


def test_missing_key_is_named():
    data = config_data()
    del data["structure"]["lumped"]["mass_kg"]
    with pytest.raises(ConfigError, match=r"structure\.lumped\.mass_kg: missing key"):
        validate_config(data, "c.yaml")


def test_wrong_type_is_named():
    msg = bad(rig={"dac": {"bits": "sixteen"}})
    assert msg.startswith("c.yaml: rig.dac.bits:") and "integer" in msg


@pytest.mark.parametrize("sections, where, allowed", [
    ({"structure": {"lumped": {"mass_kg": -0.013}}}, "structure.lumped.mass_kg",
     "greater than or equal to 1e-09"),
    ({"material": {"grid": {"n_coercive": 0}}}, "material.grid.n_coercive", "greater than or equal to 1"),
    ({"rig": {"adc": {"bits": 0}}}, "rig.adc.bits", "greater than or equal to 1"),
    ({"material": {"tau_s": 0.0}}, "material.tau_s", "greater than or equal to 1e-15"),
    ({"material": {"interaction": {"type": "normal", "std_A_per_m": -1.0}}},
     "material.interaction.std_A_per_m", "greater than 0"),
    ({"ocp": {"ipopt": {"mu_strategy": "probing"}}}, "ocp.ipopt.mu_strategy",
     "'monotone' or 'adaptive'"),
    # not-a-number and infinity would pass every bound check and poison the model
    ({"coil": {"bias_field_A_per_m": float("nan")}}, "coil.bias_field_A_per_m", "finite number"),
    ({"force": {"a1_N_per_A_m": float("inf")}}, "force.a1_N_per_A_m", "finite number"),
    ({"material": {"tau_s": float("inf")}}, "material.tau_s", "finite number"),
    ({"rig": {"noise": {"seed": -3}}}, "rig.noise.seed", "greater than or equal to 0"),
    ({"ocp": {"weights": {"Q_per_m2_s": 0.0}}}, "ocp.weights.Q_per_m2_s", "greater than 0"),
    # IPOPT options with their own keys would be overwritten (max_iter by the
    # Gauss-Newton limit) or fight them
    ({"ocp": {"ipopt": {"options": {"max_iter": 1}}}}, "ocp.ipopt",
     "options.max_iter: set ocp.ipopt.max_iter instead"),
    # checks across sections name their keys themselves
    ({"protocol": {"magnetization": {"amplitude_V": 50.0}}}, "protocol.magnetization.amplitude_V",
     "50 V is beyond the DAC range +-10 V (rig.dac.range_V)"),
    ({"protocol": {"magnetization": {"cycles": 1e300}}}, "protocol.magnetization",
     "samples at rig.sample_rate_Hz; at most 1000000"),
])
def test_non_physical_values_name_key_and_range(sections, where, allowed):
    msg = bad(**sections)
    assert msg.startswith(f"c.yaml: {where}: ") and allowed in msg


def test_selected_structure_must_be_present():
    assert "section 'rod' is missing" in bad(structure={"model": "rod"})


def test_tabulated_density_checked():
    msg = bad(material={"coercive": {"type": "tabulated", "points_A_per_m": [2.0, 1.0],
                                     "values": [1.0, 1.0]}})
    assert "strictly increasing" in msg


def test_unreadable_and_malformed_files(tmp_path):
    with pytest.raises(ConfigError, match="no such config file"):
        load_config(tmp_path / "nope.yaml")
    f = tmp_path / "broken.yaml"
    f.write_text("material: {chi_m: 3.3\n")
    with pytest.raises(ConfigError, match="not valid YAML"):
        load_config(f)
    f.write_text("- a list\n")
    with pytest.raises(ConfigError, match="mapping"):
        load_config(f)
    f.write_text(f"extends: {CONFIGS / 'oty77.yaml'}\ncoil: {{resistance_ohm: 3.0}}\n"
                 "coil: {turns_per_m: 6000}\n")              # the first would be lost
    with pytest.raises(ConfigError, match=r"line 3 .*key 'coil' given twice"):
        load_config(f)


def test_extends_cycle_is_reported(tmp_path):
    (tmp_path / "a.yaml").write_text("extends: b.yaml\n")
    (tmp_path / "b.yaml").write_text("extends: a.yaml\n")
    with pytest.raises(ConfigError, match="cycle"):
        load_config(tmp_path / "a.yaml")


def test_a_missing_base_names_the_file_that_extends_it(tmp_path):
    f = tmp_path / "mine.yaml"
    f.write_text("extends: nope.yaml\n")
    with pytest.raises(ConfigError, match=r"mine\.yaml: extends: nope\.yaml: no such config file"):
        load_config(f)
    (tmp_path / "sub").mkdir()
    f.write_text("extends: sub\n")
    with pytest.raises(ConfigError, match=r"mine\.yaml: extends: sub is a folder"):
        load_config(f)


def test_variant_helper_validates():
    assert variant(numerics={"substeps": 4}).numerics.substeps == 4


def test_field_window_must_be_ordered():
    assert "low < high" in bad(material={"grid": {"field_window_A_per_m": [7e4, 5e3]}})


def test_yaml_numbers_and_lookalikes(tmp_path):
    from hysteresis_ocp.config.loader import read_yaml
    f = tmp_path / "n.yaml"
    f.write_text("a: 1e-4\nb: 190e3\nc: 2.5E+3\nd: .5\ne: 16\nf: +\ng: '.'\nh: 1.0\ni: .inf\n")
    d = read_yaml(f)
    assert d["a"] == 1e-4 and d["b"] == 190e3 and d["c"] == 2500.0 and d["d"] == 0.5
    assert d["e"] == 16 and isinstance(d["e"], int) and d["h"] == 1.0 and d["i"] == float("inf")
    assert d["f"] == "+" and d["g"] == "."
    msg = bad(material={"tau_s": "+"})
    assert msg.startswith("c.yaml: material.tau_s:") and "number" in msg


def test_yaml_text_is_read_as_files_are():
    """parse_yaml (the benchmarks' --set KEY=VALUE): the same numbers, the same errors."""
    from hysteresis_ocp.config.loader import ConfigError, parse_yaml
    assert parse_yaml("{mumps_pivtol: 1e-4, print_timing_statistics: 'yes'}") == {
        "mumps_pivtol": 1e-4, "print_timing_statistics": "yes"}
    with pytest.raises(ConfigError, match="--set x: line 1 not valid YAML"):
        parse_yaml("{a: 1, a: 2}", "--set x")


def test_extends_an_empty_file_is_reported(tmp_path):
    (tmp_path / "empty.yaml").write_text("")
    (tmp_path / "c.yaml").write_text("extends: empty.yaml\nname: x\n")
    with pytest.raises(ConfigError, match="not a mapping"):
        load_config(tmp_path / "c.yaml")


@pytest.mark.parametrize("material, fragment", [
    ({"chi_m": 1e300}, "kernel parameter rate prefactor is 0"),
    ({"smoothing_width_A_per_m": 1e-300}, "out of floating-point range"),
    ({"smoothing_width_A_per_m": 1e300}, "out of floating-point range"),
])
def test_kernel_parameters_out_of_floating_point_range_name_the_keys(material, fragment):
    """Values whose kernel divides by zero or overflows: beyond the schema's physical
    ranges, but a Python caller can build such a config (model_copy does not validate),
    and the kernel's own check still names the keys."""
    from hysteresis_ocp.plant import Actuator
    key = next(iter(material))
    assert f"material.{key}: Input should be" in bad(material=material)     # as a file
    base = variant()
    unchecked = base.model_copy(update={"material": base.material.model_copy(update=material)})
    with pytest.raises(ConfigError) as e:
        Actuator(unchecked)
    msg = str(e.value)
    assert msg.startswith("material.chi_m, gamma_m_s2_per_kg, tau_s") and fragment in msg


def test_densities_beyond_the_field_window_are_refused():
    from hysteresis_ocp.plant import Actuator
    with pytest.raises(ConfigError, match=r"^material\.grid\.field_window_A_per_m \[5000, 75000\]: "
                       "no kernel of the grid switches in it"):
        Actuator(variant(material={"coercive": {"median_A_per_m": 5e6}}))
