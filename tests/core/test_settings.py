"""Settings: every default defined once, checked ranges, and the command line built from them."""

import pytest

from animcollage import cli
from animcollage.errors import InputError
from animcollage.settings import DEFAULTS, OPTIONS, Settings, from_arguments


def _parser(command):
    sub = next(a for a in cli.build_parser()._actions if a.dest == "command")
    return sub.choices[command]


@pytest.mark.parametrize("command", ["segment", "collage"])
def test_command_line_options_take_the_settings_defaults_and_help(command):
    parser = _parser(command)
    actions = {a.dest: a for a in parser._actions}
    named = [name for name in OPTIONS if name in actions]
    assert {"k", "samples", "seed"} <= set(named)
    # collage needs -k or --segmentation (labels to use instead), not both
    either = {a.dest for g in parser._mutually_exclusive_groups if g.required for a in g._group_actions}
    assert either == ({"k", "segmentation"} if command != "segment" else set())
    for name in named:
        action = actions[name]
        assert OPTIONS[name].metadata["cli"] in action.option_strings
        if name == "k":
            assert action.required != (name in either) and action.default is None
        else:
            assert action.default == OPTIONS[name].default
        assert OPTIONS[name].metadata["help"].replace("%", "%%") in action.help


def test_values_are_checked_and_named():
    assert Settings.from_mapping({"k": "12", "samples": 300.0}) == DEFAULTS.replace(k=12, samples=300)
    for values, message in (({"samples": 1}, "samples must be >= 2, got 1"), ({"precision": 11}, "3..10"),
                            ({"precision": 2}, "3..10"),
                            ({"k": "many"}, "-k must be an integer or 'auto'"), ({"k": 0}, "k must be >= 1"),
                            ({"offset": 0}, "offset must be positive"), ({"seed": 1.5}, "seed must be a whole"),
                            ({"shapes": 3}, "shapes must be text"), ({"kk": 3}, "unknown option")):
        with pytest.raises(InputError, match=message):
            Settings.from_mapping(values, "style 'x'")


def test_the_offset_is_relative_to_the_data_unless_given():
    assert DEFAULTS.offset_radius(2.0) == 2.0 * DEFAULTS.offset_share
    assert DEFAULTS.replace(offset=0.3).offset_radius(2.0) == 0.3


def test_a_fractional_flag_is_read_as_a_number():
    args = cli.build_parser().parse_args(["collage", "demo", "-k", "8", "--conform", "0.3", "-o", "x.npz"])
    assert from_arguments(args).conform == 0.3


def test_any_setting_is_reached_by_set_and_a_bad_one_is_named():
    parser = cli.build_parser()
    collage = ["collage", "demo", "-k", "8", "-o", "x.npz"]
    args = parser.parse_args([*collage, "--set", "sheet=0.05", "--set", "icp_iterations=12", "--set", "offset=0.3"])
    settings = from_arguments(args)
    assert (settings.sheet, settings.icp_iterations, settings.offset) == (0.05, 12, 0.3)
    assert isinstance(settings.icp_iterations, int)
    for item, message in (("bogus=1", "expected NAME=VALUE"), ("sheet", "expected NAME=VALUE"),
                          ("sheet=thin", "sheet takes a number"), ("icp_iterations=1.5", "must be a whole number"),
                          ("sheet=2", "sheet must be 0.0..1.0")):
        with pytest.raises(InputError, match=message):
            from_arguments(parser.parse_args([*collage, "--set", item]))


def test_a_bad_set_item_exits_2_with_one_line(capsys):
    assert cli.main(["segment", "demo", "-k", "8", "--set", "sheet=thin", "-o", "x.npz"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ") and "sheet" in err[0]
