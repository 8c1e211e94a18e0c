"""The floor pseudo-observation F (``likelihood.floor``, off by default): nobody stands in the floor."""

import pytest
import torch

from _synthetic import maps_for, room_cameras
from hydra import compose, initialize_config_dir

from mocap_torch.body import load_body
from mocap_torch.config import register, validate
from mocap_torch.paths import config_dir
from mocap_torch.scores import Likelihood, floor_score
from mocap_torch.track import config_hash


@pytest.fixture(scope="module")
def scene():
    body = load_body("full", height=1.75)
    q = body.zero_pose(1)
    n = body.dof_names
    q[0, n.index("tx")], q[0, n.index("ty")], q[0, n.index("heading")] = 3.0, 2.5, 0.4
    maps = maps_for(body, q, room_cameras(160, 120))
    return body, q, maps


def _heights(body, q, dz):
    """The pose ``q (1, D)`` moved up by each of ``dz``."""
    out = q.repeat(len(dz), 1)
    out[:, body.position_dofs[2]] += torch.tensor(dz, dtype=out.dtype)
    return out


def test_floor_score_is_the_depth_of_each_part_below_the_floor(scene):
    body, q, _ = scene
    qs = _heights(body, q, [0.0, 0.05, -0.03, -0.10])
    kin = body(qs)
    f = floor_score(kin.axes, kin.radii, torch.ones(body.L), 0.02)
    # the same, one part and one end at a time
    want = torch.zeros(len(qs))
    for p in range(len(qs)):
        for part in range(body.L):
            low = min(float(kin.axes[p, part, e, 2] - kin.radii[part, e]) for e in (0, 1))
            want[p] -= (max(0.0, -low) / 0.02) ** 2
    assert torch.allclose(f, want, atol=1e-4)
    assert float(f[0]) == 0.0 and float(f[1]) == 0.0  # standing on it, and above it, cost nothing
    assert float(f[3]) < float(f[2]) < -4.0  # 3 cm down costs both feet (1.5 squared each), 10 cm far more


def test_floor_is_added_to_the_weights_and_the_objective(scene):
    body, q, maps = scene
    qs = _heights(body, q, [0.0, -0.04, -0.08, 0.1])
    on, off = Likelihood(body, floor=0.02), Likelihood(body)  # the default: no floor term
    f = on.floor(qs)
    assert f is not None and off.floor(qs) is None
    assert torch.allclose(on(qs, maps) - off(qs, maps), f, atol=1e-4)
    assert torch.allclose(on.objective(qs, maps) - off.objective(qs, maps), -f, atol=1e-3)
    # a partial body pays for its own parts only: the torso alone never reaches the floor
    assert torch.allclose(on(qs, maps, parts=[0]), off(qs, maps, parts=[0]), atol=1e-5)
    # the objective's gradient lifts a sunk body
    sunk = qs[2:3].clone().requires_grad_(True)
    on.objective(sunk, maps).sum().backward()
    assert float(sunk.grad[0, body.position_dofs[2]]) < 0.0


def _compose(*overrides):
    register()
    with initialize_config_dir(config_dir=str(config_dir()), version_base="1.3"):
        return compose(config_name="track", overrides=list(overrides))


def test_floor_is_a_config_key():
    off, on = _compose(), _compose("likelihood.floor=0.02")
    assert validate(off).likelihood.floor is None and validate(on).likelihood.floor == 0.02
    assert config_hash(on) != config_hash(off) == config_hash(_compose("likelihood.floor=null"))
    with pytest.raises(Exception, match="floor"):
        validate(_compose("likelihood.floor=-1"))
