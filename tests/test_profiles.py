"""Profiles: schema, plugin params, line-numbered errors, extends."""

from __future__ import annotations

import pytest

from autobiopsy.errors import ConfigError
from autobiopsy.profiles import load_profile, validate_files


def test_valid_profile_loads_and_takes_its_name(registry, write_profile):
    path = write_profile({"seed": 4, "stages": {"detector": {"plugin": "fake"}}}, "demo.yaml")
    prof = load_profile(path, registry)
    assert prof.name == "demo" and prof.seed == 4
    assert prof.stages.detector is not None and prof.stages.detector.plugin == "fake"
    assert prof.source == str(path)


def test_misspelt_key_and_wrong_type_both_reported_with_lines(registry, write_profile):
    text = (
        "seed: 1\n"                      # 1
        "stages:\n"                      # 2
        "  detector:\n"                  # 3
        "    plugin: fake\n"             # 4
        "    params:\n"                  # 5
        "      fial: true\n"             # 6  misspelt key
        "      fail_after: lots\n"       # 7  wrong type
        "safety:\n"                      # 8
        "  force_limit_n: -3\n"          # 9  out of range
    )
    path = write_profile(text, "bad.yaml")
    with pytest.raises(ConfigError) as exc:
        load_profile(path, registry)
    problems = exc.value.problems
    assert f"{path}:6: stages.detector.params.fial: unknown key" in problems
    assert any(p.startswith(f"{path}:7: stages.detector.params.fail_after:") for p in problems)
    assert any(p.startswith(f"{path}:9: safety.force_limit_n:") for p in problems)
    assert len(problems) == 3


def test_unknown_plugin_lists_the_installed_ones(registry, write_profile):
    path = write_profile("stages:\n  clusterer:\n    plugin: dbscna\n")
    with pytest.raises(ConfigError) as exc:
        load_profile(path, registry)
    (problem,) = exc.value.problems
    assert problem.startswith(f"{path}:3: stages.clusterer.plugin: unknown clusterer plugin "
                              "'dbscna'; installed: ")
    assert "fake" in problem


def test_unknown_slot_and_top_level_key(registry, write_profile):
    path = write_profile("devices:\n  armm: {plugin: fake}\nsede: 3\n")
    problems = validate_files([path], registry)
    assert f"{path}:2: devices.armm: unknown key" in problems
    assert f"{path}:3: sede: unknown key" in problems


def test_extends_overrides_and_errors_point_at_the_right_file(registry, tmp_path):
    base = tmp_path / "base.yaml"
    base.write_text("seed: 1\nstages:\n  detector:\n    plugin: fake\n    params:\n"
                    "      fail_after: 3\n  clusterer: {plugin: fake}\n")
    child = tmp_path / "child.yaml"
    child.write_text("extends: base.yaml\nseed: 9\nstages:\n  detector:\n    params:\n"
                     "      interrupt: true\n")
    prof = load_profile(child, registry)
    assert prof.seed == 9
    assert prof.stages.detector is not None
    assert prof.stages.detector.params == {"fail_after": 3, "interrupt": True}
    assert prof.stages.clusterer is not None
    bad = tmp_path / "bad.yaml"
    bad.write_text("extends: base.yaml\nstages:\n  detector:\n    params:\n      fail: maybe\n")
    problems = validate_files([bad], registry)
    assert problems == [f"{bad}:5: stages.detector.params.fail: Input should be a valid "
                        "boolean, unable to interpret input"]
    # an error inherited from the base names the base file
    base.write_text("stages:\n  detector:\n    plugin: fake\n    params: {fail_after: x}\n")
    problems = validate_files([child], registry)
    assert len(problems) == 1 and problems[0].startswith(f"{base}:4:")


def test_changing_plugin_in_child_replaces_params(registry, tmp_path):
    (tmp_path / "base.yaml").write_text(
        "stages:\n  detector:\n    plugin: blobs\n    params: {blur_px: 3}\n")
    child = tmp_path / "c.yaml"
    child.write_text("extends: base\nstages:\n  detector:\n    plugin: fake\n")
    prof = load_profile(child, registry)
    assert prof.stages.detector is not None and prof.stages.detector.params == {}


def test_extends_cycle_and_missing_parent(registry, tmp_path):
    a, b = tmp_path / "a.yaml", tmp_path / "b.yaml"
    a.write_text("extends: b.yaml\n")
    b.write_text("extends: a.yaml\n")
    with pytest.raises(ConfigError, match="cycle"):
        load_profile(a, registry)
    c = tmp_path / "c.yaml"
    c.write_text("seed: 1\nextends: nowhere.yaml\n")
    with pytest.raises(ConfigError) as exc:
        load_profile(c, registry)
    assert exc.value.problems[0].startswith(f"{c}:2: extends: no such profile")


def test_malformed_yaml_and_missing_file(registry, tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("seed: 1\nstages: [\n")
    with pytest.raises(ConfigError) as exc:
        load_profile(bad, registry)
    assert exc.value.problems[0].startswith(f"{bad}:")
    assert "invalid YAML" in exc.value.problems[0]
    with pytest.raises(ConfigError, match="no such profile"):
        load_profile(tmp_path / "none.yaml", registry)


def test_duplicate_key(registry, tmp_path):
    bad = tmp_path / "dup.yaml"
    bad.write_text("seed: 1\nseed: 2\n")
    with pytest.raises(ConfigError, match=r"dup.yaml:2: seed: duplicate key"):
        load_profile(bad, registry)


def test_shipped_profiles_are_valid():
    from pathlib import Path

    root = Path(__file__).resolve().parents[1] / "profiles"
    files = sorted(root.glob("*.yaml"))
    assert files, "no profiles shipped"
    assert validate_files(list(files)) == []
