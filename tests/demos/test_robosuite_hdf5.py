"""robosuite hdf5 interop, on a file written in the test by robosuite's own DataCollectionWrapper + gather."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
import torch
from tensordict import TensorDict

pytestmark = pytest.mark.door
h5py = pytest.importorskip("h5py", reason='needs the [door] extra (h5py not installed): pip install -e ".[dev,door]"')


@pytest.fixture(scope="module")
def robosuite_file(tmp_path_factory):
    """A one-demo ``demo.hdf5``: our expert driving plain robosuite through DataCollectionWrapper."""
    from robosuite.scripts.collect_human_demonstrations import gather_demonstrations_as_hdf5
    from robosuite.wrappers import DataCollectionWrapper

    from tvr_rl.demos.door_policies import RobosuiteDoorView, expert
    from tvr_rl.envs.door import make_robosuite_door

    root = tmp_path_factory.mktemp("robosuite_demo")
    raw = make_robosuite_door(camera=False, horizon=300, seed=5)
    env = DataCollectionWrapper(raw, str(root / "raw"))
    env.reset()
    policy = expert(RobosuiteDoorView(env), 5)
    for _ in range(200):
        env.step(policy.act())
        if raw._check_success():
            break
    env.step(policy.act())  # gather drops the state after the last action
    env.close()
    gather_demonstrations_as_hdf5(str(root / "raw"), str(root), json.dumps({"env_name": "Door", "robots": "Panda"}))
    return root / "demo.hdf5"


@pytest.fixture(scope="module")
def imported(robosuite_file, tmp_path_factory):
    from tvr_rl.demos.robosuite_hdf5 import import_robosuite

    out = tmp_path_factory.mktemp("imported")
    return import_robosuite(robosuite_file, out, image_size=64)


@pytest.mark.slow
def test_import_replays_robosuite_demo(robosuite_file, imported):
    from tvr_rl.demos.storage import load_demo, load_demo_meta

    assert [p.name for p in imported] == ["demo_0000"]
    demo, meta = load_demo(imported[0]), load_demo_meta(imported[0])
    with h5py.File(robosuite_file) as f:
        actions = f["data/demo_1/actions"][:]
    assert demo.shape[0] == len(actions) and meta["success"] and meta["source_demo"] == "demo_1"
    assert torch.equal(demo["action"], torch.from_numpy(actions).float())
    assert demo["pixels"].shape[1:] == (64, 64, 3) and demo["force_torque"].shape[1:] == (32, 6)
    # bitwise up to the float32 rounding of the actions in our format
    assert meta["replay_max_state_error"] < 1e-5


@pytest.mark.slow
def test_imported_demo_restores_exactly(imported):
    from tvr_rl.demos.storage import load_demo
    from tvr_rl.envs.door import DoorEnv

    demo = load_demo(imported[0])
    env = DoorEnv(camera=False)
    for t0 in (0, 60):  # the first step (robosuite's stale controller cache) and mid-unlatching
        td = env.reset(TensorDict({"sim_state": demo["sim_state"][t0].clone()}, []), set_state=True)
        for t in range(t0, t0 + 3):
            td["action"] = demo["action"][t]
            td = env.step(td)
            for key in td["next"].keys():
                if key in demo["next"].keys():
                    assert torch.equal(td["next", key], demo["next", key][t]), (t, key)
            td = env.step_mdp(td)
    env.close()


@pytest.mark.slow
def test_export_round_trip(robosuite_file, imported, tmp_path):
    from tvr_rl.demos.robosuite_hdf5 import export_robosuite, import_robosuite
    from tvr_rl.demos.storage import load_demo

    out = export_robosuite(imported[0].parent, tmp_path / "back.hdf5")
    with h5py.File(robosuite_file) as a, h5py.File(out) as b:
        assert b["data"].attrs["env"] == "Door"
        assert b["data/demo_1/states"].shape == a["data/demo_1/states"].shape
        assert np.array_equal(b["data/demo_1/states"][0], a["data/demo_1/states"][0])
        assert np.abs(b["data/demo_1/states"][:] - a["data/demo_1/states"][:]).max() < 1e-5
        assert "Door_main" in b["data/demo_1"].attrs["model_file"]
    # short re-import: our export carries our sim_state, so the replay is exact
    with h5py.File(out, "a") as f:
        for key in ("states", "actions", "sim_states"):
            data = f[f"data/demo_1/{key}"][:12]
            del f[f"data/demo_1/{key}"]
            f[f"data/demo_1/{key}"] = data
    again = load_demo(import_robosuite(out, tmp_path / "again", image_size=64)[0])
    first = load_demo(imported[0])
    for key in again["next"].keys():
        if key not in ("done", "truncated"):  # the shortened copy ends at its own horizon
            assert torch.equal(again["next", key], first["next", key][:12]), key
    assert again["next", "truncated"][-1]


def _copy(src, dst, edit):
    shutil.copy(src, dst)
    with h5py.File(dst, "a") as f:
        edit(f)
    return dst


def test_bad_files_raise_clear_errors(robosuite_file, tmp_path):
    from tvr_rl.demos.robosuite_hdf5 import import_robosuite

    def other_env(f):
        f["data"].attrs["env"] = "Lift"

    def no_actions(f):
        del f["data/demo_1/actions"]

    def no_model(f):
        del f["data/demo_1"].attrs["model_file"]

    cases = {
        "lift.hdf5": (other_env, "'Lift'"),
        "no_actions.hdf5": (no_actions, "actions"),
        "no_model.hdf5": (no_model, "model_file"),
    }
    for name, (edit, message) in cases.items():
        bad = _copy(robosuite_file, tmp_path / name, edit)
        with pytest.raises(ValueError, match=message) as err:
            import_robosuite(bad, tmp_path / "out")
        assert name in str(err.value)
    text = tmp_path / "not.hdf5"
    text.write_text("not hdf5")
    with pytest.raises(ValueError, match="not an hdf5 file"):
        import_robosuite(text, tmp_path / "out")
    with h5py.File(tmp_path / "empty.hdf5", "w") as f:
        f.create_group("other")
    with pytest.raises(ValueError, match="no 'data' group"):
        import_robosuite(tmp_path / "empty.hdf5", tmp_path / "out")
    assert not (tmp_path / "out").exists()


def test_an_overwrite_that_fails_late_keeps_the_old_demos(robosuite_file, imported, tmp_path):
    """``import_robosuite(..., overwrite=True)`` writes into a hidden folder and moves the demos in at the end: a file
    that fails in the replay (states of another robot) leaves the old demos byte for byte and no hidden folder; a
    fresh folder's failed import leaves no folder."""
    from tvr_rl.demos.robosuite_hdf5 import import_robosuite

    out = tmp_path / "demos"
    shutil.copytree(imported[0].parent, out)
    before = {p: p.read_bytes() for p in sorted(out.rglob("*")) if p.is_file()}

    def second_of_other_robot(f):  # demo_1 replays (into demo_0000), demo_2 fails after it
        f.copy("data/demo_1", "data/demo_2")
        states = f["data/demo_2/states"][:]
        del f["data/demo_2/states"]
        f["data/demo_2/states"] = states[:, :-1]

    bad = _copy(robosuite_file, tmp_path / "other_robot.hdf5", second_of_other_robot)
    with pytest.raises(ValueError, match="was it recorded with another robot"):
        import_robosuite(bad, out, image_size=32, overwrite=True)  # demo_0000 at 32 px would differ from the old
    assert {p: p.read_bytes() for p in sorted(out.rglob("*")) if p.is_file()} == before
    assert sorted(p.name for p in out.iterdir()) == ["demo_0000"]
    with pytest.raises(ValueError, match="was it recorded with another robot"):
        import_robosuite(bad, tmp_path / "fresh", image_size=64)
    assert not (tmp_path / "fresh").exists()
