"""Every SD carries its protocol and whether it is comparable to published (obman_train) SD."""

from __future__ import annotations

import dataclasses

import pytest

from graspeval.physics.config import SimConfig
from graspeval.physics.provenance import SD_KEYS, provenance_of, sd_provenance, sd_statement
from graspeval.physics.simulator import SDSimulator


def _record(protocol: str = "obman", **config) -> dict:
    return SDSimulator(config=dataclasses.replace(SimConfig(), **config), protocol_name=protocol).protocol


def test_only_obman_exact_with_reference_settings_is_comparable():
    assert sd_provenance(_record("obman-exact"))["comparable_to_published"] is True
    for protocol in ("obman", "obman-vhacd"):
        prov = sd_provenance(_record(protocol))
        assert prov["comparable_to_published"] is False
        assert protocol in prov["why_not"] and "obman-exact" in prov["statement"]
    changed = sd_provenance(_record("obman-exact", object_mass=0.5))
    assert changed["comparable_to_published"] is False and "object_mass 0.5" in changed["why_not"]
    convex = sd_provenance(_record("obman", hand_geometry="convex"))
    assert convex["comparable_to_published"] is False and "convex" in convex["why_not"]


def test_every_sd_key_is_labelled_and_cross_check_never_comparable():
    prov = sd_provenance(_record("obman-exact"))
    assert set(SD_KEYS) <= set(prov["keys"])
    assert all(prov["keys"][k]["comparable_to_published"] for k in SD_KEYS)
    for key in ("sd_mujoco_cm", "sd_convex_hand_cm"):
        assert prov["keys"][key]["comparable_to_published"] is False


def test_statement_is_one_sentence_naming_protocol_and_replicates():
    text = sd_statement(_record("obman"))
    assert text.startswith("SD comes from protocol obman and is not comparable")
    jittered = SDSimulator(protocol_name="obman-exact", jitter=4).protocol
    assert "mean of 5 runs" in sd_statement(jittered) and "is comparable" in sd_statement(jittered)
    assert sd_statement(None) is None and sd_provenance(None) is None
    assert sd_provenance({"simulator": "<custom>"})["comparable_to_published"] is False


@pytest.mark.parametrize("stored", [True, False])
def test_provenance_of_old_and_new_metrics(stored):
    record = _record("obman-vhacd")
    metrics = {"protocol": {"simulation": record}}
    if stored:
        metrics["sd_provenance"] = sd_provenance(record)
    assert provenance_of(metrics) == sd_provenance(record)
    assert provenance_of({"protocol": {"simulation": None}}) is None
