from __future__ import annotations

import pytest
import torch

from perception.config import CFMConfig, DFMConfig, EncoderConfig, Flow6DConfig, RegressionConfig, TrainConfig
from tests.perception.synthetic import make_samples


def tiny_encoder(**kw) -> EncoderConfig:
    return EncoderConfig(num_points=256, sa1_centroids=32, sa1_neighbors=16, sa1_mlp=(16, 32), sa2_centroids=8,
                         sa2_neighbors=8, sa2_mlp=(32,), global_mlp=(64,), **kw)


def tiny_flow6d(**kw) -> Flow6DConfig:
    return Flow6DConfig(category="mug", encoder=tiny_encoder(), dfm=DFMConfig(hidden=64, num_layers=2, bin_embedding=4, time_embedding=8),
                        cfm=CFMConfig(hidden=64, num_layers=2, time_embedding=8, anchor_steps=2), **kw)


def tiny_train(out, model: str = "flow6d", **kw) -> TrainConfig:
    return TrainConfig(out=str(out), model=model, flow6d=tiny_flow6d(),
                       regression=RegressionConfig(category="mug", encoder=tiny_encoder(), hidden=64, num_layers=2),
                       minutes=0, batch_size=16, progress=False, **kw)


@pytest.fixture(autouse=True)
def _deterministic():
    torch.manual_seed(0)
    torch.set_num_threads(1)
    yield


@pytest.fixture(scope="session")
def samples():
    return make_samples(48, seed=0, category="mug", num_points=300)


@pytest.fixture(scope="session")
def trained_ckpt(tmp_path_factory, samples):
    from perception.train import train

    out = tmp_path_factory.mktemp("ckpt") / "mug.pt"
    train(tiny_train(out, max_steps=2), samples=samples)
    return out


def tiny_laptop_train(out, model: str = "flow6d", **kw) -> TrainConfig:
    """A tiny articulated (laptop: 2 parts, 1 joint) run on `make_laptop_samples` clouds."""
    from perception.config import JointConfig

    joints = JointConfig(hidden=64, num_layers=2)
    f = tiny_flow6d()
    f.category, f.num_parts, f.num_joints, f.joints = "laptop", 2, 1, joints
    r = RegressionConfig(category="laptop", num_parts=2, num_joints=1, encoder=tiny_encoder(), hidden=64, num_layers=2,
                         joints=joints)
    return TrainConfig(out=str(out), model=model, flow6d=f, regression=r, minutes=0, batch_size=16, progress=False, **kw)


@pytest.fixture(scope="session")
def laptop_samples():
    from tests.perception.synthetic import make_laptop_samples

    return make_laptop_samples(40, seed=0, num_points=300)


@pytest.fixture(scope="session")
def laptop_ckpt(tmp_path_factory, laptop_samples):
    from perception.train import train

    out = tmp_path_factory.mktemp("laptop") / "laptop.pt"
    train(tiny_laptop_train(out, max_steps=2), samples=laptop_samples)
    return out
