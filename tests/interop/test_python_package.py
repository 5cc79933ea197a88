"""fmrl's Python package (python/, built into .venv by scripts/setup-python.sh) against
Gymnasium's own checker, an independent numpy re-implementation of the game's f32 physics,
`fmrl eval` run as a process, onnx and onnxruntime: the environments are Gymnasium's, their
trajectories are the game's bit for bit, a held-out evaluation from Python is `fmrl eval`'s,
policies survive ONNX both ways, and bad input raises a clear Python exception."""
import json
import pickle

import gymnasium as gym
import numpy as np
import onnx
import onnxruntime as ort
import pytest
from gymnasium.utils.env_checker import check_env
from onnx import TensorProto, helper, numpy_helper

import fmrl
from conftest import fmrl as fmrl_cli
from test_onnx_vnnlib import state_samples

F = np.float32


def test_the_environments_pass_gymnasiums_checks():
    check_env(fmrl.PongEnv(), skip_render_check=True)
    # Registered with Gymnasium, wrappers and all.
    env = gym.make("fmrl/Pong-v0")
    check_env(env.unwrapped, skip_render_check=True)
    obs, info = env.reset(seed=11)
    assert env.observation_space.contains(obs) and "serve_seed" in info
    vec = gym.make_vec("fmrl/Pong-v0", num_envs=8, vectorization_mode="vector_entry_point")
    assert isinstance(vec.unwrapped, fmrl.PongVectorEnv) and vec.num_envs == 8
    obs, _ = vec.reset(seed=11)
    assert obs.dtype == np.float32 and vec.observation_space.contains(obs)
    assert vec.metadata["autoreset_mode"] == gym.vector.AutoresetMode.NEXT_STEP
    vec.close()


def reference_tick(cfg, s, action):
    """One tick of the game in numpy float32, written from the physics in core::pong's module
    docs (paddle, opponent, ball with wall reflection, tick), not from its code."""
    lo, hi = F(cfg["paddle_half_width"]), F(cfg["width"]) - F(cfg["paddle_half_width"])
    speed, width = F(cfg["paddle_speed"]), F(cfg["width"])
    s = dict(s)
    s["paddle_x"] = np.clip(F(s["paddle_x"]) + F(action - 1) * speed, lo, hi)
    toward = np.clip(F(s["ball_x"]) - F(s["opponent_x"]), -speed, speed)
    s["opponent_x"] = np.clip(F(s["opponent_x"]) + toward, lo, hi)
    x, vx = F(s["ball_x"]) + F(s["ball_vx"]), F(s["ball_vx"])
    if x < 0:
        x, vx = -x, -vx
    elif x > width:
        x, vx = F(2) * width - x, -vx
    s["ball_x"], s["ball_vx"] = x, vx
    s["ball_y"] = F(s["ball_y"]) + F(s["ball_vy"])
    s["step"] += 1
    over = s["ball_y"] <= 0
    half = F(cfg["paddle_half_width"]) - F(cfg["catch_margin"])
    gap = F(s["ball_x"]) - F(s["paddle_x"])
    returned = abs(gap) <= half or (s["paddle_x"] >= hi and gap >= 0) or (s["paddle_x"] <= lo and gap <= 0)
    reward = (1.0 if returned else -1.0) if over else 0.0
    return s, reward, bool(over)


def obs_of(s):
    return np.array([s["ball_x"], s["ball_y"], s["ball_vx"], s["ball_vy"], s["paddle_x"]], dtype=F)


def test_trajectories_are_the_games_bit_for_bit():
    """3,000 serves with random actions: PongEnv against the numpy reference tick by tick, and
    a vector of 16 games against PongEnv playing the same serves of the same stream."""
    rng = np.random.default_rng(5)
    env = fmrl.PongEnv()
    cfg = env.config
    serves, ticks, actions_of = 3000, 0, []
    outcomes = {"returned": 0, "missed": 0}
    trajectories = []
    for k in range(serves):
        obs, _ = env.reset(seed=42) if k == 0 else env.reset()
        s = env.state()
        assert np.array_equal(obs, obs_of(s))
        acts, traj, done = [], [obs], False
        while not done:
            a = int(rng.integers(3))
            obs, reward, terminated, truncated, info = env.step(a)
            s, ref_reward, ref_over = reference_tick(cfg, s, a)
            assert np.array_equal(obs, obs_of(s)), (k, len(acts), obs, obs_of(s))
            assert (reward, terminated) == (ref_reward, ref_over), (k, len(acts))
            assert env.state() == {key: (v.item() if hasattr(v, "item") else v) for key, v in s.items()}
            acts.append(a)
            traj.append(obs)
            done = terminated or truncated
        outcomes[info["outcome"]] += 1
        ticks += len(acts)
        actions_of.append(acts)
        trajectories.append(np.array(traj))
    print(f"{serves} serves, {ticks} ticks, {outcomes}")
    assert outcomes["returned"] > 0 and outcomes["missed"] > 0

    # The vector env plays serve i in game i first, then hands later serves to games in the
    # order they finish: replay the same per-serve actions and compare every trajectory.
    n = 16
    vec = fmrl.make_vector_env(n)
    obs, _ = vec.reset(seed=42)
    playing = list(range(n))  # serve index per game
    tick = [0] * n
    got = {i: [obs[i]] for i in range(n)}
    next_serve, finished = n, 0
    pending = [False] * n
    while finished < serves:
        acts = np.array([actions_of[playing[g]][tick[g]] if not pending[g] and playing[g] < serves else 1
                         for g in range(n)])
        obs, rewards, terminated, truncated, infos = vec.step(acts)
        for g in range(n):
            if pending[g]:  # next-step autoreset: this step started the game's next serve
                pending[g] = False
                playing[g], tick[g] = next_serve, 0
                next_serve += 1
                if playing[g] < serves:
                    got[playing[g]] = [obs[g]]
                continue
            if playing[g] >= serves:
                continue
            tick[g] += 1
            got[playing[g]].append(obs[g])
            if terminated[g] or truncated[g]:
                assert terminated[g] and rewards[g] in (1.0, -1.0) and infos == {}
                assert np.array_equal(np.array(got[playing[g]]), trajectories[playing[g]]), playing[g]
                finished += 1
                pending[g] = True
    vec.close()


def test_a_held_out_evaluation_from_python_is_fmrl_evals(trained, tmp_path):
    """The same serves and the same misses as `fmrl eval`, whether fmrl runs the policy, a
    Python callable runs it, or onnxruntime runs its ONNX export."""
    policy_file = trained / "reinforce.fmrlpol"
    cli = json.loads(fmrl_cli("eval", "--policy", str(policy_file), "--serves", "3000", "--json"))
    policy = fmrl.load_policy(policy_file)
    ours = fmrl.evaluate(policy, serves=3000)
    assert cli["misses"] > 0, "a policy that misses is needed for this comparison"
    keys = ["serves", "misses", "returned", "truncated", "steps", "first_missed_seeds", "seed"]
    assert {k: ours[k] for k in keys} == {k: cli[k] for k in keys}
    assert fmrl.evaluate(str(policy_file), serves=3000)["first_missed_seeds"] == cli["first_missed_seeds"]

    def greedy(obs):
        return policy.act(obs)

    by_callable = fmrl.evaluate(greedy, serves=3000)
    assert {k: by_callable[k] for k in keys} == {k: cli[k] for k in keys}
    assert by_callable["controller"] == "python greedy"

    model = tmp_path / "policy.onnx"
    fmrl.export_onnx(policy, model)
    session = ort.InferenceSession(str(model))
    by_onnxruntime = fmrl.evaluate(lambda obs: session.run(None, {"obs": obs})[0].argmax(axis=1), serves=3000)
    assert by_onnxruntime["misses"] == cli["misses"]
    # Another seed is another set of serves.
    other = json.loads(fmrl_cli("eval", "--policy", str(policy_file), "--serves", "500", "--seed", "9", "--json"))
    assert fmrl.evaluate(policy, serves=500, seed=9)["first_missed_seeds"] == other["first_missed_seeds"]


def test_onnx_round_trips_keep_every_action(trained, tmp_path):
    x = state_samples(np.random.default_rng(3), 10_000)
    for name in ["reinforce", "dagger"]:
        policy = fmrl.load_policy(trained / f"{name}.fmrlpol")
        for fixed in (False, True):
            model = tmp_path / f"{name}-{fixed}.onnx"
            fmrl.export_onnx(policy, model, fixed_batch=fixed)
            back = fmrl.load_onnx(model)
            assert back.sha256 == policy.sha256, "the same network, parameter for parameter"
            assert np.array_equal(back.act(x), policy.act(x))
            assert np.array_equal(back.logits(x), policy.logits(x))
        # Saved and loaded as .fmrlpol, and through pickling-free copies: the same again.
        fmrl.save_policy(back, tmp_path / f"{name}.fmrlpol")
        assert fmrl.load_policy(tmp_path / f"{name}.fmrlpol").sha256 == policy.sha256


def torch_style_model(path, layers):
    """A ReLU network as PyTorch's exporter writes an `nn.Sequential` of Linear and ReLU:
    MatMul by `(in, out)` weights, then Add of the bias; no input normalisation."""
    nodes, inits, current = [], [], "input"
    for i, (w, b) in enumerate(layers):
        inits += [numpy_helper.from_array(w.T.copy(), f"w{i}"), numpy_helper.from_array(b, f"b{i}")]
        nodes += [helper.make_node("MatMul", [current, f"w{i}"], [f"m{i}"]),
                  helper.make_node("Add", [f"m{i}", f"b{i}"], [f"a{i}"])]
        current = f"a{i}"
        if i + 1 < len(layers):
            nodes.append(helper.make_node("Relu", [current], [f"r{i}"]))
            current = f"r{i}"
    nodes.append(helper.make_node("Identity", [current], ["logits"]))
    graph = helper.make_graph(nodes, "mlp", [helper.make_tensor_value_info("input", TensorProto.FLOAT, ["batch", 5])],
                              [helper.make_tensor_value_info("logits", TensorProto.FLOAT, ["batch", 3])], inits)
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 13)], ir_version=8)
    onnx.checker.check_model(model)
    onnx.save(model, str(path))


def test_a_network_trained_elsewhere_is_imported_and_certifiable(tmp_path):
    rng = np.random.default_rng(8)
    sizes = [5, 16, 16, 3]
    layers = [(rng.normal(0, 1 / np.sqrt(a), (b, a)).astype(F), rng.normal(0, 0.1, b).astype(F))
              for a, b in zip(sizes, sizes[1:])]
    torch_style_model(tmp_path / "ppo.onnx", layers)
    policy = fmrl.load_onnx(tmp_path / "ppo.onnx")
    assert policy.layer_sizes == sizes and policy.input_offset == [0.0] * 5 and policy.input_scale == [1.0] * 5
    for (w, b), (w2, b2) in zip(layers, policy.layers()):
        assert np.array_equal(w, w2) and np.array_equal(b, b2)
    x = state_samples(np.random.default_rng(4), 10_000)
    theirs = ort.InferenceSession(str(tmp_path / "ppo.onnx")).run(None, {"input": x})[0]
    ours = policy.logits(x)
    assert np.abs(ours - theirs).max() <= 1e-5
    top = np.sort(theirs, axis=1)
    clear = top[:, -1] - top[:, -2] > 1e-4  # summation order may flip a near-tie, nothing else
    assert clear.mean() > 0.99
    assert np.array_equal(policy.act(x)[clear], theirs.argmax(axis=1)[clear])
    # Saved for the command line: fmrl evaluates it like any of its own policies.
    fmrl.save_policy(policy, tmp_path / "ppo.fmrlpol")
    cli = json.loads(fmrl_cli("eval", "--policy", str(tmp_path / "ppo.fmrlpol"), "--serves", "200", "--json"))
    assert fmrl.evaluate(policy, serves=200)["misses"] == cli["misses"]

    # Certified from Python: this untrained network misses, so failing boxes are found, each
    # serve is missed when PongEnv plays it, and the independent checker accepts the
    # certificate and rejects it once a failing box is relabelled certified.
    cert = tmp_path / "ppo.cert.jsonl"
    summary = fmrl.certify(policy, time_limit=3, threads=1, out=cert)
    parts = summary["certified_fraction"] + summary["failing_fraction"] + summary["open_fraction"]
    assert abs(parts - 1) < 1e-9 and summary["failing"] > 0, summary
    env = fmrl.PongEnv()
    for serve in summary["failing_serves"][:20]:
        obs, _ = env.reset(options={"serve": serve})
        done = False
        while not done:
            obs, reward, terminated, truncated, info = env.step(policy.act(obs))
            done = terminated or truncated
        assert info["outcome"] == "missed", serve
    report = fmrl.check_certificate(cert, policy)
    assert (report["boxes"], report["failing"]) == (summary["boxes"], summary["failing"])
    lines = cert.read_text().splitlines()
    i = next(k for k, line in enumerate(lines) if '"failing"' in line and k > 0)
    box = json.loads(lines[i])
    box["status"] = "certified"
    box.pop("serve", None)
    lines[i] = json.dumps(box)
    (tmp_path / "tampered.jsonl").write_text("\n".join(lines) + "\n")
    with pytest.raises(ValueError, match="rejected|not a valid certificate"):
        fmrl.check_certificate(tmp_path / "tampered.jsonl", policy)
    with pytest.raises(ValueError, match="rejected"):
        fmrl.check_certificate(cert, fmrl.Policy.random([8], 2, json.dumps(env.config)))


def test_bad_input_raises_clear_python_exceptions(tmp_path):
    env = fmrl.PongEnv()
    with pytest.raises(RuntimeError, match="call reset"):
        env.step(1)
    env.reset(seed=1)
    for bad, what in [(3, "is not 0"), (-1, "is not 0"), (np.nan, "not an integer"), (1.0, "not an integer"),
                      (np.array([1, 2]), "one action")]:
        with pytest.raises(ValueError, match=what):
            env.step(bad)
    env.close()
    with pytest.raises(RuntimeError, match="closed"):
        env.reset()
    with pytest.raises(ValueError, match="unknown game parameters"):
        fmrl.PongEnv({"paddle_speeed": 0.02})
    with pytest.raises(ValueError, match="paddle_speed"):
        fmrl.PongEnv({"paddle_speed": -1.0})

    vec = fmrl.make_vector_env(4)
    with pytest.raises(RuntimeError, match="reset"):
        vec.step(np.ones(4, dtype=np.int64))
    vec.reset(seed=2)
    for bad, what in [(np.ones(3, dtype=np.int64), r"shape \(3,\)"), (np.full(4, np.nan), "not integers"),
                      (np.array([0, 1, 2, 7]), "action 7 of game 3"), (np.ones((4, 1), dtype=np.int64), "shape")]:
        with pytest.raises(ValueError, match=what):
            vec.step(bad)
    vec.close()
    with pytest.raises(RuntimeError, match="closed"):
        vec.step(np.ones(4, dtype=np.int64))
    with pytest.raises(ValueError, match="positive integer"):
        fmrl.make_vector_env(0)

    policy = fmrl.Policy.random([8], 1, json.dumps(fmrl.PongEnv().config))
    with pytest.raises(ValueError, match="5"):
        policy.act(np.zeros((2, 4), dtype=F))
    with pytest.raises(ValueError, match="finite"):
        policy.act(np.full((1, 5), np.nan, dtype=F))
    with pytest.raises(ValueError, match="one int64 action|not integers"):
        fmrl.evaluate(lambda obs: np.full(len(obs), np.nan), serves=10)
    with pytest.raises(ValueError, match="returned|shape"):
        fmrl.evaluate(lambda obs: np.ones(len(obs) + 1, dtype=np.int64), serves=10)
    with pytest.raises(ZeroDivisionError):
        fmrl.evaluate(lambda obs: 1 / 0, serves=10)
    with pytest.raises(ValueError, match="non-negative"):
        fmrl.evaluate(policy, serves=-1)

    garbage = tmp_path / "garbage.fmrlpol"
    garbage.write_bytes(b"not a policy")
    with pytest.raises(OSError, match="garbage.fmrlpol"):
        fmrl.load_policy(garbage)
    with pytest.raises(OSError, match="missing.fmrlpol"):
        fmrl.load_policy(tmp_path / "missing.fmrlpol")
    with pytest.raises(ValueError, match="shape|inputs"):
        fmrl.Policy.from_layers([np.zeros((3, 4), F)], [np.zeros(3, F)], [0.0] * 5, [1.0] * 5)

    # An ONNX model with an operation fmrl cannot run is refused, naming the node.
    rng = np.random.default_rng(1)
    torch_style_model(tmp_path / "tanh.onnx", [(rng.normal(size=(8, 5)).astype(F), np.zeros(8, F)),
                                               (rng.normal(size=(3, 8)).astype(F), np.zeros(3, F))])
    m = onnx.load(str(tmp_path / "tanh.onnx"))
    for node in m.graph.node:
        if node.op_type == "Relu":
            node.op_type = "Tanh"
    onnx.save(m, str(tmp_path / "tanh.onnx"))
    with pytest.raises(ValueError, match="Tanh"):
        fmrl.load_onnx(tmp_path / "tanh.onnx")
    with pytest.raises(TypeError):
        pickle.dumps(policy)  # a native object: save it with save_policy instead


def test_the_bench_times_the_vector_env_beside_the_batch_simulator():
    import sys
    from conftest import ROOT
    report = json.loads(fmrl_cli("bench", "--quick", "--sections", "python", "--python", sys.executable,
                                 "--policy", str(ROOT / "docs/verification/dagger.fmrlpol"), "--out", "-", "--json"))
    p = report["python"]
    assert p["envs"] == 256 and p["rust_steps_per_s"] > 0 and p["python_steps_per_s"] > 0, p
    assert abs(p["ratio"] - p["python_steps_per_s"] / p["rust_steps_per_s"]) < 1e-9
    assert p["gymnasium"] == gym.__version__
    [target] = [t for t in report["targets"] if "make_vector_env" in t["what"]]
    assert target["met"] == (p["ratio"] >= 0.5)


def test_the_baselines_see_the_observations_fmrls_networks_see():
    """The baseline experiment trains on observations normalised outside the network and
    hands fmrl the network with the normalisation inside: the same numbers, bit for bit."""
    from fmrl import baselines

    offset, scale = (np.array(v, dtype=F) for v in fmrl.observation_normalizer())
    env = baselines.Normalized(fmrl.PongEnv(), offset, scale)
    raw = fmrl.PongEnv()
    obs, _ = env.reset(seed=4)
    raw_obs, _ = raw.reset(seed=4)
    assert obs.dtype == F and env.observation_space.contains(obs)
    rng = np.random.default_rng(2)
    inner = fmrl.Policy.random([16, 16], 3, json.dumps(raw.config))
    assert (inner.input_offset, inner.input_scale) == fmrl.observation_normalizer()
    w = [l[0] for l in inner.layers()]
    b = [l[1] for l in inner.layers()]
    outside = fmrl.Policy.from_layers(w, b, [0.0] * 5, [1.0] * 5)
    states = state_samples(rng, 10_000)
    assert np.array_equal(inner.logits(states), outside.logits((states - offset) * scale))
    for _ in range(200):
        a = int(rng.integers(3))
        obs, *_, t, tr, _ = env.step(a)
        raw_obs, *_, t2, tr2, _ = raw.step(a)
        assert np.array_equal(obs, (raw_obs - offset) * scale)
        if t or tr:
            obs, _ = env.reset()
            raw.reset()
    assert baselines.checkpoints(250_000) == [10_000, 20_000, 50_000, 100_000, 200_000, 250_000]
