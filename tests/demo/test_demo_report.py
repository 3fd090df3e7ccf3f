"""The demo report's description of the trained model follows the component switches."""

from __future__ import annotations

from savo.demo.report import describe_model


def test_the_full_model_and_old_reports_without_switches():
    assert describe_model({"code": True, "lstm": True, "gan": True, "tc": True}) == "The full model"
    assert describe_model(None) == "The full model"  # reports written before the switches were recorded


def test_a_partial_model_lists_what_is_on_and_off():
    text = describe_model({"code": True, "lstm": True, "gan": False, "tc": False})
    assert text == "The model with codes and LSTM, without GAN and trajectory consistency"
    assert describe_model({"code": False, "lstm": False, "gan": False, "tc": True}) == (
        "The model with trajectory consistency, without codes, LSTM and GAN"
    )
