"""The artifact's metadata as one typed record: parsed once, checked against vehicle and period."""

from __future__ import annotations

import dataclasses
import json

import pytest

from policy.metadata import PolicyMetadata, PolicyMetadataError, PolicyMismatch, PolicyMismatchError
from sim.vehicle import bundled_vehicle, load_vehicle

LAYOUT = "x,y,z,u,v,w,phi,theta,psi,p,q,r,dx,dy,dz"


@pytest.fixture(scope="module")
def vehicle():
    return load_vehicle(bundled_vehicle("thesis"))


def strings(vehicle, **changes) -> dict[str, str]:
    meta = {"obs_layout": LAYOUT, "action_low_rad_s": "100", "action_high_rad_s": "750",
            "control_period_s": "0.02", "task": "position", "reward": "type2",
            "vehicle_sha256": vehicle.sha256(), "train_steps": "1000", "seed": "0",
            "producer_version": "quadrl test"}
    return meta | changes


def test_the_strings_become_typed_fields_and_stay_readable(vehicle):
    meta = PolicyMetadata.parse(strings(vehicle, task_config=json.dumps({"delta_limit_m": 0.4}),
                                        state_layout="trim_x,trim_y", state_init="[0.1, 0]",
                                        training_config="{}"))
    assert meta.obs_layout == tuple(LAYOUT.split(",")) and meta.control_period_s == 0.02
    assert (meta.train_steps, meta.seed) == (1000, 0) and meta.task_config["delta_limit_m"] == 0.4
    assert meta.state_layout == ("trim_x", "trim_y") and meta.state_init == (0.1, 0.0)
    assert meta.strings["training_config"] == "{}" and not meta.target_trim.enabled
    with pytest.raises(dataclasses.FrozenInstanceError):
        meta.seed = 1
    with pytest.raises(TypeError):
        meta.task_config["delta_limit_m"] = 0.0


@pytest.mark.parametrize("changes, key", [
    ({"obs_layout": "x,y,z,bogus"}, "obs_layout"),
    ({"seed": "zero"}, "seed"),
    ({"control_period_s": "-0.02"}, "control_period_s"),
    ({"action_high_rad_s": "50"}, "action_high_rad_s"),
    ({"task_config": "not json"}, "task_config"),
    ({"task_config": "[1, 2]"}, "task_config"),
    ({"state_layout": "trim_x", "state_init": "[0, 1]"}, "state_init"),
    ({"in_graph": "everything"}, "in_graph"),
    ({"vehicle_sha256": "ABC"}, "vehicle_sha256"),
    ({"reward": " "}, "reward"),
])
def test_a_bad_value_is_refused_naming_its_key(vehicle, changes, key):
    with pytest.raises(PolicyMetadataError, match=key):
        PolicyMetadata.parse(strings(vehicle, **changes))


def test_a_missing_key_is_named(vehicle):
    meta = strings(vehicle)
    del meta["producer_version"]
    with pytest.raises(PolicyMetadataError, match="missing producer_version"):
        PolicyMetadata.parse(meta)


def test_a_policy_that_fits_the_vehicle_and_period_matches(vehicle):
    meta = PolicyMetadata.parse(strings(vehicle))
    assert meta.mismatch(vehicle) is None and meta.mismatch(vehicle, 0.02) is None


@pytest.mark.parametrize("changes, period, key", [
    ({"vehicle_sha256": "0" * 64}, None, "vehicle_sha256"),
    ({"action_low_rad_s": "0"}, None, "action_low_rad_s"),
    ({"action_high_rad_s": "800"}, None, "action_high_rad_s"),
    ({}, 0.004, "control_period_s"),
    ({"obs_layout": "x,y,z,u,v,w,phi,theta,psi,p,q,r,dx,dy,dz,a1,a2,a3,a4,ix,iy,iz"}, None, "obs_layout"),
])
def test_a_policy_that_does_not_fit_is_refused_naming_the_key(vehicle, changes, period, key):
    mismatch = PolicyMetadata.parse(strings(vehicle, **changes)).mismatch(vehicle, period)
    assert isinstance(mismatch, PolicyMismatch) and mismatch.key == key and key in mismatch


def test_the_mismatch_message_shows_both_values(vehicle):
    mismatch = PolicyMetadata.parse(strings(vehicle, vehicle_sha256="f" * 64)).mismatch(vehicle)
    assert "f" * 64 in mismatch and vehicle.sha256() in mismatch


def test_expected_values_compare_after_parsing_and_name_what_differs(vehicle):
    meta = PolicyMetadata.parse(strings(vehicle, control_period_s="0.020", exported_actor="averaged"))
    meta.expect({"control_period_s": 0.02, "seed": "0", "obs_layout": LAYOUT, "exported_actor": "averaged"})
    with pytest.raises(PolicyMismatchError, match="task is 'position' but the runtime expects 'hover'"):
        meta.expect({"task": "hover"})
    with pytest.raises(PolicyMismatchError, match="metadata has no init_from"):
        meta.expect({"init_from": "x.pt"})
