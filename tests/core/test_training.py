"""What every `semloc train-*` command shares (core/training.py): checkpoints written whole, and resuming
from the last one with the model, the optimizer, the epoch, the best score and the history restored, or
an error naming the file when it is damaged or of another training config."""
from __future__ import annotations

import json

import pytest
import torch

from semloc.core.errors import SemlocError
from semloc.core.training import atomic_save, resume, save_last


def _net_and_opt(seed: int):
    torch.manual_seed(seed)
    net = torch.nn.Sequential(torch.nn.Linear(3, 4), torch.nn.BatchNorm1d(4), torch.nn.Linear(4, 2))
    return net, torch.optim.Adam(net.parameters(), lr=0.01)


def _train(net, opt, steps: int) -> None:
    g = torch.Generator().manual_seed(1)
    for _ in range(steps):
        x = torch.randn(8, 3, generator=g)
        loss = net(x).square().mean()
        opt.zero_grad()
        loss.backward()
        opt.step()


def test_atomic_save_then_load_gives_the_object_back(tmp_path):
    obj = {"w": torch.arange(6, dtype=torch.float32).reshape(2, 3), "epoch": 4, "name": "x", "nested": [1, 2.5]}
    path = tmp_path / "sub" / "ck.pt"
    atomic_save(obj, path)
    back = torch.load(path, weights_only=True)
    assert set(back) == {"w", "epoch", "name", "nested"}
    assert back["w"].tolist() == [[0.0, 1.0, 2.0], [3.0, 4.0, 5.0]] and back["w"].dtype == torch.float32
    assert back["epoch"] == 4 and back["name"] == "x" and back["nested"] == [1, 2.5]
    assert [p.name for p in path.parent.iterdir()] == ["ck.pt"]


def test_a_save_that_fails_leaves_the_previous_checkpoint(tmp_path):
    path = tmp_path / "last.pt"
    atomic_save({"epoch": 1}, path)
    with pytest.raises(Exception):
        atomic_save({"epoch": 2, "not picklable": lambda: None}, path)     # fails inside torch.save
    assert torch.load(path, weights_only=True) == {"epoch": 1}
    assert [p.name for p in tmp_path.iterdir()] == ["last.pt"]


def test_save_last_then_resume_restores_the_training_state(tmp_path):
    net, opt = _net_and_opt(0)
    _train(net, opt, 3)
    want_params = {k: v.clone() for k, v in net.state_dict().items()}
    want_moments = {i: {k: v.clone() if torch.is_tensor(v) else v for k, v in s.items()} for i, s in opt.state_dict()["state"].items()}
    history = [{"epoch": 1, "loss": 0.5}, {"epoch": 2, "loss": 0.25, "miou": {"all": 0.125}}]
    path = tmp_path / "last.pt"
    save_last(path, net, opt, epoch=2, best=0.75, history=history, conf_key="conf-A", cur_itrs=30)

    net2, opt2 = _net_and_opt(1)                         # another initialization, a fresh optimizer
    assert not torch.equal(net2[0].weight, want_params["0.weight"])
    assert opt2.state_dict()["state"] == {}
    got = resume(path, net2, opt2, "conf-A")
    assert got == (3, history, 0.75)                       # the next epoch, the history, the best score
    assert isinstance(got[2], float)
    for k, v in net2.state_dict().items():                 # parameters and BatchNorm's running statistics
        assert torch.equal(v, want_params[k]), k
    state = opt2.state_dict()["state"]
    assert sorted(state) == sorted(want_moments) and len(state) == 6     # 3 layers x (weight, bias)
    for i, s in state.items():
        assert int(s["step"]) == 3
        assert torch.equal(s["exp_avg"], want_moments[i]["exp_avg"]) and torch.equal(s["exp_avg_sq"], want_moments[i]["exp_avg_sq"])
    assert opt2.param_groups[0]["lr"] == 0.01
    # the restored optimizer steps on the restored parameters: the same next step as without the interruption
    _train(net, opt, 1)
    _train(net2, opt2, 1)
    assert all(torch.equal(a, b) for a, b in zip(net.state_dict().values(), net2.state_dict().values()))


def test_save_last_records_the_extra_keys(tmp_path):
    net, opt = _net_and_opt(0)
    save_last(tmp_path / "last.pt", net, opt, 0, -1.0, [], "k", cur_itrs=12, arch={"layers": 3})
    ck = torch.load(tmp_path / "last.pt", weights_only=True)
    assert ck["cur_itrs"] == 12 and ck["arch"] == {"layers": 3}
    assert ck["epoch"] == 0 and ck["best_score"] == -1.0 and ck["train_conf"] == "k" and json.loads(ck["history"]) == []


def test_resume_without_a_file_is_none(tmp_path):
    net, opt = _net_and_opt(0)
    assert resume(tmp_path / "last.pt", net, opt, "k") is None


def test_resume_refuses_a_checkpoint_of_another_training_config(tmp_path):
    net, opt = _net_and_opt(0)
    path = tmp_path / "last.pt"
    save_last(path, net, opt, 5, 0.5, [{"epoch": 1}], "conf-A")
    net2, opt2 = _net_and_opt(1)
    before = {k: v.clone() for k, v in net2.state_dict().items()}
    with pytest.raises(SemlocError, match="was written by another training config; use another out= or resume=false") as e:
        resume(path, net2, opt2, "conf-B")
    assert str(path) in str(e.value)
    assert all(torch.equal(v, before[k]) for k, v in net2.state_dict().items())   # nothing was loaded
    assert opt2.state_dict()["state"] == {}


@pytest.mark.parametrize("damage", ["truncated", "garbage", "empty", "foreign"])
def test_a_damaged_checkpoint_is_an_error_naming_it(tmp_path, damage):
    net, opt = _net_and_opt(0)
    path = tmp_path / "last.pt"
    save_last(path, net, opt, 1, 0.1, [], "k")
    if damage == "truncated":
        path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    elif damage == "garbage":
        path.write_bytes(b"not a torch file at all" * 10)
    elif damage == "empty":
        path.write_bytes(b"")
    else:                                                    # a torch file, but no training checkpoint
        torch.save({"state_dict": net.state_dict()}, path)
    with pytest.raises(SemlocError, match="is damaged") as e:
        resume(path, net, opt, "k")
    msg = str(e.value)
    assert str(path) in msg and "delete it to train from the start" in msg and "\n" not in msg
    if damage == "foreign":
        assert "not a semloc training checkpoint" in msg
