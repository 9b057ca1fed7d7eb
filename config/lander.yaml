# Parameters of the lander setup: `--ros-args --params-file <share>/config/lander.yaml`.
# Generated from the nodes' PARAMETERS (python -m ua2mdc_ros.tools.parameter_docs --write):
# every parameter at its default. Node names are matched with a wildcard namespace, so the
# file works under any vehicle namespace.

/**/sim_bridge:
  ros__parameters:
    # `lander` (windy Lunar Lander) or `point_mass` (the second vehicle:
    # sim_bridge/point_mass.py)
    vehicle: lander
    # env seed of the first episode; seeds the condition schedule too
    seed: 0
    # wind conditions per episode (lander): `variable` (Table I), `extreme` (wind 20,
    # turbulence 2), `fixed` (wind_power, turbulence_power), `heavy` (extreme wind, gravity
    # -11.5: never met in training)
    scenario: variable
    # wind power with scenario `fixed`
    wind_power: 10.0
    # turbulence power with scenario `fixed`
    turbulence_power: 1.0
    # stop after this many episodes (0: never)
    episodes: 0
    # `lockstep` (step on each command; training) or `realtime` (a timer at `rate_hz` holds the
    # latest command)
    mode: lockstep
    # real-time step rate (the env runs at 50 Hz)
    rate_hz: 50.0
    # no command for this long: apply `fallback_command`, count it
    command_timeout_s: 0.5
    # applied on a command timeout; [] the middle of the vehicle's bounds (the lander's [0, 0],
    # engines off); checked against the vehicle's size and bounds at start
    fallback_command: []
    # frame of the odometry
    frame_id: world
    # lockstep: hold the next observation while more than this many transitions await the
    # trainer's updates (`learned`), so training through ROS keeps one update per step; only
    # once a trainer has reported (no trainer, no wait); 0: never wait. It steps on after 10 s
    # of trainer silence
    max_unlearned: 4
    # paced: begin only once a trainer listens and has reported on `learned`, however long
    # discovery takes (training through ROS); false: begin without one if none is on the graph
    # yet (the demo)
    wait_for_trainer: false
    # begin only once this many readers listen to `observation` (the policy; 2 with a recorder
    # that must hold the flight from its first step, however long discovery takes)
    wait_for_readers: 1
    # fly validation episodes on a trainer's signed request (the episodes `train --validate-
    # every` flies, no transitions sent), and selection episodes on choose_policy's; false: the
    # vehicle says it cannot
    accept_validation: true
    # the key that signs the trainer's requests, the weights key ("":
    # $ROS_HOME/ua2mdc/weights.key)
    weights_key_file: ""

/**/policy_node:
  ros__parameters:
    # checkpoint or crowd file; "" the shipped crowd (fresh weights if none ships),
    # `ua2mdc_lander` the single shipped policy, `none` fresh weights; with `backend` onnx an
    # exported `.onnx` ("" the shipped one)
    checkpoint: ""
    # `torch` (a checkpoint; takes weights from a trainer) or `onnx` (an exported graph run by
    # onnxruntime, never imports torch, flies fixed weights)
    backend: torch
    # algorithm for fresh weights
    algorithm: ua2mdc
    # observation values per message (set: checked against the checkpoint)
    # observation_size: the checkpoint's unless set here or with -p
    # command lower bounds (set: checked against the checkpoint)
    # action_low: the checkpoint's unless set here or with -p
    # command upper bounds (set: checked against the checkpoint)
    # action_high: the checkpoint's unless set here or with -p
    # `explore` (training: noisy candidates, `ucb_lambda`) or `deploy` (noise-free action among
    # the candidates, `deploy_lambda`) (run-time)
    mode: deploy
    # CVaR level of the decisions (run-time)
    # alpha: the checkpoint's unless set here or with -p
    # UCB lambda while exploring (run-time)
    # ucb_lambda: the checkpoint's unless set here or with -p
    # lambda when deployed; negative penalises critic disagreement (pessimistic) (run-time)
    # deploy_lambda: the checkpoint's unless set here or with -p
    # candidate actions per decision (run-time)
    # num_candidates: the checkpoint's unless set here or with -p
    # deployed decisions go through the uncertainty shield: where the chosen action's epistemic
    # spread exceeds `shield_threshold`, decide again at `shield_alpha` with `shield_lambda`
    # (docs/ALGORITHM.md: the uncertainty shield) (run-time)
    shield: false
    # epistemic spread above which the shield decides (the checkpoint's calibration:
    # calibrate_shield; 0: not calibrated, the shield stays off) (run-time)
    # shield_threshold: the checkpoint's unless set here or with -p
    # the shield's CVaR level (never above `alpha`) (run-time)
    shield_alpha: 0.1
    # the shield's lambda (negative: penalise critic disagreement) (run-time)
    shield_lambda: -1.0
    # diagnostics WARN above this epistemic spread
    epistemic_warn_threshold: 50.0
    # an observation with a value beyond +- this is refused (counted)
    max_observation_abs: 10000.0
    # take weights from a trainer (training through ROS); false: fly the checkpoint and nothing
    # else (a deployed vehicle)
    follow_trainer: false
    # with `follow_trainer`: where its trainer ships weights (an absolute name: its trainer's
    # `weights_topic`)
    weights_topic: /ua2mdc/weights
    # with `follow_trainer`: the trainer run to follow (its first start, ns since the epoch, as
    # the trainer logs it); 0: the first run adopted. Never: weights of another run, untrained,
    # older than those flying, or a replay
    trainer_run: 0
    # the key weights must be signed with ("": $ROS_HOME/ua2mdc/weights.key, created on first
    # use; a named file must exist)
    weights_key_file: ""
    # no observation for this long: fallback command, diagnostics ERROR
    input_timeout_s: 1.0
    # published when input stops, and in place of any non-finite or out-of-bounds decision; []
    # the middle of the bounds; checked against the vehicle's size and bounds at start
    fallback_command: []
    # seed of the parameter noise
    seed: 0

/**/trainer_node:
  ros__parameters:
    # a registered algorithm, with its defaults (Table II for ua2mdc)
    algorithm: ua2mdc
    # the observation size every vehicle must have (checked per vehicle, and against
    # `resume.pt` at start)
    observation_size: 8
    # command lower bounds every vehicle must have
    action_low: [-1.0, -1.0]
    # command upper bounds every vehicle must have
    action_high: [1.0, 1.0]
    # owed updates beyond this are forgone and counted (`updates_forgone`, diagnostics WARN):
    # vehicles faster than the learner should be paced
    max_updates_owed: 10000.0
    # gradient updates owed per stored transition
    updates_per_transition: 1.0
    # ship weights after this many updates
    publish_every_updates: 250
    # write `latest.pt` and `resume.pt` this often (and at shutdown)
    checkpoint_every_updates: 5000
    # and at least this often (seconds) while learning
    checkpoint_every_s: 300.0
    # let a fresh start overwrite a trained run's files in `checkpoint_dir` (refused otherwise)
    overwrite_checkpoints: false
    # folder for `latest.pt`, `best.pt` (by validation; without one, the best window of 100
    # training episodes), `validation.csv` and `resume.pt` (`none` or "": none)
    checkpoint_dir: trainer_checkpoints
    # ask a vehicle that can for validation episodes every this many training episodes (0:
    # never)
    validate_every: 50
    # episodes per validation: half in normal conditions, half in the hardest (an even number)
    validation_episodes: 50
    # stop training once 2 validations in a row are safe (no crash, >= 90 % successes in each
    # half), and ask the vehicles to stop
    until_safe: false
    # the algorithm's hyperparameters that differ from its defaults, as a JSON object
    # (`{"cvar_alpha": 0.1}`; `train --help` lists them); a fresh start only
    config: ""
    # continue from `checkpoint_dir/resume.pt` when present
    resume: true
    # replay memory T
    buffer_size: 1000000
    # the updates' matmuls: `bf16` where the CPU has native bf16 (`auto`), or `fp32` / `bf16`;
    # weights, losses and the policy stay float32; a resumed run keeps its own
    precision: auto
    # start from these weights (and their algorithm) when not resuming
    initial_checkpoint: ""
    # seed of initialisation, masks and sampling
    seed: 0
    # one or several vehicles to learn from (absolute names)
    vehicle_namespaces: ["/lander"]
    # transitions with an observation value beyond +- this are refused (counted)
    max_observation_abs: 10000.0
    # transitions with a reward beyond +- this are refused (counted)
    max_reward_abs: 10000.0
    # transition messages larger than this are refused before they are deserialised (counted)
    max_message_bytes: 65536
    # where the signed weights are shipped (an absolute name; several trainers on one domain:
    # one each, and their policies follow it with their own `weights_topic`)
    weights_topic: /ua2mdc/weights
    # the key that signs the weights ("": $ROS_HOME/ua2mdc/weights.key, created on first use)
    weights_key_file: ""
    # log per-episode scalars to TensorBoard here ("": off)
    tensorboard_dir: ""

/**/monitor:
  ros__parameters:
    # stop after this many landings with a summary (0: never)
    episodes: 0

/**/recorder:
  ros__parameters:
    # MCAP file ("": `flight_<date>_<time>.mcap` in the working folder)
    output: ""
    # stop (and close the file) after this many landings (0: at Ctrl-C)
    episodes: 0
