"""Versioned MIT range presets: firmware in the name, old names as aliases."""

from __future__ import annotations

import pytest

from qddleg_core.devices import mit_protocol as mit
from qddleg_core.errors import ConfigError


def test_firmware_versions_are_separate_presets_and_old_names_alias_them() -> None:
    presets = mit.load_mit_presets()
    assert presets["AK80-9@fw-manual-1.0.8"].velocity_max_rad_s == 50.0
    assert presets["AK80-9@fw-alt-25.64"].velocity_max_rad_s == 25.64
    assert presets["AK70-10@fw-manual-1.0.8"].torque_max_nm == 25.0
    assert presets["AK70-10@fw-alt-24"].torque_max_nm == 24.0
    for alias, target in (("AK80-9", "AK80-9@fw-manual-1.0.8"),
                          ("AK70-10", "AK70-10@fw-manual-1.0.8")):
        assert presets[alias] is presets[target] and presets[alias].model == target
    assert all(p.firmware for name, p in presets.items() if "@" in name)
    # the two AK80-9 tables read one reply differently: the velocity field's code means
    # twice the speed on the +-50 table
    frame = mit.pack_reply(presets["AK80-9@fw-alt-25.64"], 1, 0.0, 20.0, 0.0)
    wrong = mit.unpack_reply(presets["AK80-9@fw-manual-1.0.8"], frame).velocity_rad_s
    assert wrong == pytest.approx(20.0 * 50.0 / 25.64, rel=2e-3)


def test_bad_aliases_are_refused(tmp_path) -> None:
    spec = ("mit_motors:\n  X@fw-1:\n    position_min_rad: -1\n    position_max_rad: 1\n"
            "    velocity_min_rad_s: -1\n    velocity_max_rad_s: 1\n    torque_min_nm: -1\n"
            "    torque_max_nm: 1\n    kp_min: 0\n    kp_max: 1\n    kd_min: 0\n    kd_max: 1\n")
    path = tmp_path / "m.yaml"
    path.write_text(spec + "aliases:\n  X: X@fw-2\n")
    with pytest.raises(ConfigError, match="names no preset"):
        mit.load_mit_presets(path)
    path.write_text(spec + "aliases:\n  X@fw-1: X@fw-1\n")
    with pytest.raises(ConfigError, match="shadows"):
        mit.load_mit_presets(path)
    path.write_text(spec + "aliases:\n  X: X@fw-1\n")
    assert mit.load_mit_presets(path)["X"].model == "X@fw-1"
