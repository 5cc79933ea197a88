# ROS 2 parameters of the fmrl pipeline (used by `fmrl launch`, launch_scripts/pipeline.sh and
# launch_scripts/fmrl.launch.py). Node names: the launcher starts /fmrl/learner,
# /fmrl/diagnoser_<k>, /fmrl/verifier_<k> and, per simulator/actor pair,
# /fmrl/pair_<i>/pong_sim and /fmrl/pair_<i>/policy_actor. Each node's parameters are in
# ARCHITECTURE.md's parameter table (and `ros2 param describe`).
/**:
  ros__parameters: {}

/fmrl/learner:
  ros__parameters:
    seed: 0
    # Training plays a stricter game: a return needs the ball this much nearer the paddle's
    # centre, so the policy returns serves with room to spare and its certificate over the game
    # itself can close (docs/catch-margin.md). The simulators, the diagnosers and the recorder
    # (which names the game in the bag) take the same value.
    catch_margin: &catch_margin 0.02
    reinforce_steps: 3000000      # the warm-up that yields the paper's "poor policy"
    max_labels: 5000
    max_iterations: 40
    failures_per_iteration: 40
    serves_per_iteration: 100000  # a version that plays these without a miss ends DAgger
    # Validation picks the policy DAgger hands on, so it must tell a 1e-5 miss rate from a
    # 1e-4 one: 50,000 serves (in process, about a second per check). With 10,000, a run
    # ended with a policy that missed 1 of the 10,000 held-out serves.
    validation_serves: 50000
    repair_rounds: 5
    # Each certification may take the target's whole budget: a policy certified on all of the
    # serve space ends the run as soon as its certificate covers it.
    certify_budget_s: 600.0
    eta: 0.01
    answer_timeout_s: 120.0

/**/pong_sim:
  ros__parameters:
    catch_margin: *catch_margin
    envs: 256
    # Games stepped while the learner runs REINFORCE. Keep it at or below its 128 serves per
    # update: with 256 games, REINFORCE over DDS collapsed to one action (89.7% validation
    # misses after 3e6 steps, against 29.8% with 64 games and 26.5% in process).
    reinforce_envs: 64
    stream: training
    wait_for_learner: true        # nothing played before the learner's first status
    action_timeout_ms: 0          # wait for the actor as long as it takes
    view_hz: 10.0
    view_games: 4

/**/policy_actor:
  ros__parameters:
    exploration: auto             # sample during REINFORCE, greedy afterwards

/fmrl/diagnoser_*:
  ros__parameters:
    catch_margin: *catch_margin
    max_pending: 10000

/fmrl/recorder:
  ros__parameters:
    catch_margin: *catch_margin

/fmrl/verifier_*:
  ros__parameters:
    eta: 0.01
    timeout_ms: 20000
    threads: 1
