"""Experiment configs: every named one loads; bad files are refused with the key's name."""
import pytest

from evolve import config


@pytest.mark.parametrize("name", config.NAMED)
def test_named_configs_load(name):
    cfg = config.load_config(name)
    assert cfg.experiment.kind in ("tmaze", "eight-goal")
    again = config.loads_config(config.dumps_config(cfg), "roundtrip")
    assert again.to_dict() == cfg.to_dict()


@pytest.mark.parametrize("text,match", [
    ("[experiment]\nkind = 'tmaze'\n[ga]\npopulaton = 8\n", r"unknown key ga\.populaton"),
    ("[experiment]\nkind = 'tmaze'\n[gaa]\n", r"unknown section \[gaa\]"),
    ("[experiment]\nkind = 'tmaze'\n[ga]\npopulation = 'many'\n", r"ga\.population = 'many'"),
    ("[experiment]\nkind = 'tmaze'\n[ga]\nmutation_rate = 1.5\n", r"ga\.mutation_rate"),
    ("[experiment]\nkind = 'tmaze'\n[sim]\nmotor_noise = 1\n", r"sim\.motor_noise"),
    ("[experiment]\nkind = 'tmaze'\n[ga]\npopulation = 4\nparents = 8\n", r"ga\.parents"),
    ("[experiment]\nkind = 'nine-goal'\n", r"experiment\.kind"),
    ("[ga]\npopulation = 8\n", r"missing experiment\.kind"),
    ("", "empty config"),
    ("[experiment\nkind=", "not valid TOML"),
    ("[experiment]\nkind = 'tmaze'\n[network]\nadd_groups = [['relay', '2', 'relay']]\n",
     r"network\.add_groups = \[\['relay', '2', 'relay'\]\] is invalid; expected .*\[name, size"),
    ("[experiment]\nkind = 'tmaze'\n[network]\nadd_groups = [['relay', 2, 'lower']]\n",
     r"level 'lower' is split"),
    ("[experiment]\nkind = 'tmaze'\n[genome]\nblock_ranges = {tau_relay = [30.0, 100.0]}\n",
     r"unknown key 'tau_relay'.*genome block"),
    ("[experiment]\nkind = 'tmaze'\n[genome]\nblock_ranges = {tau_control = [30.0, 3.0]}\n",
     r"genome: ranges 'tau_control': range \[30.0, 3.0\] must be finite with lo < hi"),
    ("[experiment]\nkind = 'eight-goal'\n[fitness]\npartial_credit = 0.05\n",
     r"partial_credit .* give fitness\.scales two or more"),
])
def test_bad_configs_are_refused_by_name(tmp_path, text, match):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(config.ConfigError, match=match) as e:
        config.load_config(path)
    assert "\n" not in str(e.value)


def test_binary_garbage_and_missing_file(tmp_path):
    path = tmp_path / "bin.toml"
    path.write_bytes(bytes(range(256)))
    with pytest.raises(config.ConfigError, match="UTF-8"):
        config.load_config(path)
    with pytest.raises(config.ConfigError, match="no such file"):
        config.load_config(tmp_path / "none.toml")


def test_a_user_file_overrides_its_kinds_defaults(tmp_path):
    path = tmp_path / "mine.toml"
    path.write_text("[experiment]\nkind = 'tmaze'\n[ga]\npopulation = 40\nparents = 10\n")
    cfg = config.load_config(path)
    assert cfg.ga.population == 40 and cfg.fitness.steps == 500 and cfg.parents == 10
    assert cfg.experiment.name == "mine"
