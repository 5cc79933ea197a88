"""An independent secured peer: eProsima Fast DDS from Debian (libfastrtps, built with its DDS
Security plugins), configured from an enclave that `fmrl security` wrote, holding a policy
actor's least-privilege permissions. Against a secured simulator/actor pair on its domain it

- completes the PKI-DH authentication with the simulator and the actor (Fast DDS reports each
  remote participant authorized);
- receives the simulator's states, a topic its permissions allow, and they decode from the
  .msg types as the simulator's StateBatch samples;
- cannot create a reader of expert_labels: Fast DDS's own access control reads fmrl's
  permissions document as fmrl means it.

The peer (tests/peers/fastdds_secure_peer.cpp) is built by scripts/setup-secure-peer.sh."""
import json
import os
import subprocess

from conftest import ROOT, fmrl_bin
from test_cyclone import idl_types, node_bin

PEER = ROOT / "target" / "peers" / "fastdds_secure_peer"
SIM = "/fmrl/pair_0/pong_sim"
ACTOR = "/fmrl/pair_0/policy_actor"
PEER_ENCLAVE = "/fmrl/fastdds_peer"


def security(*args):
    out = subprocess.run([fmrl_bin(), "security", *args, "--json"], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout)


def peer_bin():
    assert PEER.exists(), f"{PEER} is missing: scripts/setup-secure-peer.sh builds it (scripts/test.sh runs it)"
    return str(PEER)


def test_a_fast_dds_peer_with_an_fmrl_enclave_authenticates_and_receives_what_it_may(trained, tmp_path):
    T = idl_types()
    domain = 190 + os.getpid() % 30
    ks = tmp_path / "keystore"
    security("create-keystore", str(ks), "--domain-id", str(domain))
    for enclave in (SIM, ACTOR):
        security("create-enclave", str(ks), enclave, "--domain-id", str(domain))
    security("create-enclave", str(ks), PEER_ENCLAVE, "--kind", "policy_actor", "--domain-id", str(domain))
    peer_dir = str(ks / "enclaves" / PEER_ENCLAVE.lstrip("/"))
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_SECURITY_ENABLE="true",
               ROS_SECURITY_STRATEGY="Enforce", ROS_SECURITY_KEYSTORE=str(ks))

    # Its permissions do not allow reading expert_labels: Fast DDS refuses the reader.
    refused = subprocess.run([peer_bin(), "--enclave", peer_dir, "--topic", "rt/fmrl/expert_labels",
                              "--type", "pong_msgs::msg::dds_::ExpertLabels_", "--count", "1",
                              "--timeout", "1"], env=env, capture_output=True, text=True, timeout=60)
    assert refused.returncode == 2 and "no reader of rt/fmrl/expert_labels" in refused.stderr, refused.stderr

    wanted = 20
    # The peer also waits for both nodes' handshakes: the actor's may finish after the samples.
    peer = subprocess.Popen([peer_bin(), "--enclave", peer_dir, "--topic", "rt/fmrl/pair_0/states",
                             "--type", "pong_msgs::msg::dds_::StateBatch_", "--count", str(wanted),
                             "--participants", "2", "--timeout", "90"],
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    shared = ["-r", "trajectories:=/fmrl/trajectories", "-r", "failures:=/fmrl/failures",
              "-r", "pipeline_status:=/fmrl/pipeline_status", "-r", "policy_weights:=/fmrl/policy_weights"]
    actor = subprocess.Popen([node_bin("policy_actor"), "--ros-args", "-r", "__ns:=/fmrl/pair_0", "-e", ACTOR,
                              "-p", f"policy_file:={trained / 'dagger.fmrlpol'}", *shared],
                             env=env, stderr=open(tmp_path / "policy_actor.log", "w"))
    # The simulator plays until the peer has its samples, however long the handshakes take.
    sim_log = tmp_path / "pong_sim.log"
    with open(sim_log, "w") as log:
        sim = subprocess.Popen([node_bin("pong_sim"), "--ros-args", "-r", "__ns:=/fmrl/pair_0", "-e", SIM,
                                "-p", "serves:=0", "-p", "envs:=8", "-p", "action_timeout_ms:=60000", *shared],
                               env=env, stdout=subprocess.DEVNULL, stderr=log)
    try:
        out, err = peer.communicate(timeout=120)
    finally:
        for p in (sim, actor, peer):
            if p.poll() is None:
                p.terminate()
        sim_code = sim.wait(timeout=10)
        actor.wait(timeout=10)
    sim_err = sim_log.read_text()
    actor_err = (tmp_path / "policy_actor.log").read_text()
    assert sim_code == 0, f"pong_sim must exit cleanly on SIGTERM:\n{sim_err[-3000:]}"
    for name, log in [("pong_sim", sim_err), ("policy_actor", actor_err)]:
        assert "DDS Security on" in log, f"{name} ran unsecured:\n{log[-2000:]}"
    events = [json.loads(line) for line in out.splitlines() if line.startswith("{")]
    print([e for e in events if e["event"] != "sample"], f"{sum(e['event'] == 'sample' for e in events)} samples")
    assert peer.returncode == 0, f"the peer got too few samples:\n{out[-3000:]}\n{err[-3000:]}"

    authorized = {e["participant"] for e in events if e["event"] == "authentication" and e["authorized"]}
    assert len(authorized) >= 2, f"the simulator and the actor authenticate: {events}"
    samples = [e for e in events if e["event"] == "sample"]
    assert len(samples) >= wanted
    assert {s["writer"] for s in samples} <= authorized, "states come from an authenticated participant"
    for s in samples:
        batch = T["StateBatch"].deserialize(bytes.fromhex(s["cdr"]))
        assert batch.id.producer == SIM
        assert len(batch.env_ids) == len(batch.states) == 8
        assert all(0.0 <= g.ball_x <= 1.0 and 0.05 <= g.paddle_x <= 0.95 for g in batch.states)
