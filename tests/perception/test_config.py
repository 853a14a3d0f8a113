import pytest

from perception.config import CFMConfig, DFMConfig, EncoderConfig, Flow6DConfig, TrainConfig


def test_round_trip_through_dict():
    cfg = TrainConfig(out="x.pt", flow6d=Flow6DConfig(frame="camera", dfm=DFMConfig(loss="ce")))
    again = TrainConfig.from_dict(cfg.to_dict())
    assert again == cfg and isinstance(again.flow6d.encoder.sa1_mlp, tuple)


@pytest.mark.parametrize("make, message", [
    (lambda: DFMConfig(loss="kl"), "dfm.loss must be one of"),
    (lambda: Flow6DConfig(frame="world"), "frame must be one of"),
    (lambda: CFMConfig(anchor_source="oracle"), "anchor_source"),
    (lambda: EncoderConfig(sa1_centroids=2000), "sa1_centroids"),
    (lambda: TrainConfig(minutes=0, max_steps=0), "time budget"),
    (lambda: TrainConfig(device="tpu"), "device"),
    (lambda: DFMConfig(step_size=2.0), "step_size"),
])
def test_validation_messages(make, message):
    with pytest.raises(ValueError, match=message) as e:
        make()
    assert "Got" in str(e.value)


def test_unknown_field_is_an_error():
    with pytest.raises(ValueError, match="no field"):
        DFMConfig.from_dict({"losss": "ce"})


def test_debug_caps_steps():
    assert TrainConfig(debug=True).max_steps == 3
