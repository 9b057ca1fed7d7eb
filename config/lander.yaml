# Parameters of the lander setup: `--ros-args --params-file <share>/config/lander.yaml`.
# Node names are matched with a wildcard namespace, so the file works under any vehicle namespace.
/**/sim_bridge:
  ros__parameters:
    vehicle: lander           # lander | point_mass (a second vehicle: 5 observations, 2 actions)
    seed: 0
    scenario: variable        # variable (Table I) | extreme (20 / 2) | fixed
    wind_power: 10.0          # with scenario fixed
    turbulence_power: 1.0     # with scenario fixed
    episodes: 0               # 0: run until stopped
    mode: lockstep            # lockstep (training, as fast as the loop allows) | realtime
    rate_hz: 50.0
    command_timeout_s: 0.5
    fallback_command: [0.0, 0.0]   # engines off
    max_unlearned: 4          # lockstep: wait for the trainer (when one reports) beyond this
    frame_id: world

/**/policy_node:
  ros__parameters:
    checkpoint: ""            # "": the shipped pretrained policy
    mode: deploy              # deploy | explore
    # alpha, ucb_lambda, deploy_lambda, num_candidates: the checkpoint's (what it was trained
    # with) unless set here or with -p; all four change at run time (ros2 param set)
    epistemic_warn_threshold: 50.0
    max_observation_abs: 10000.0
    weights_key_file: ""      # "": $ROS_HOME/ua2mdc/weights.key (created on first use)
    input_timeout_s: 1.0
    fallback_command: [0.0, 0.0]
    observation_size: 8
    action_low: [-1.0, -1.0]
    action_high: [1.0, 1.0]

/**/trainer_node:
  ros__parameters:
    algorithm: ua2mdc
    vehicle_namespaces: ["/lander"]
    updates_per_transition: 1.0
    publish_every_updates: 250
    checkpoint_every_updates: 5000
    checkpoint_dir: trainer_checkpoints
    resume: true
    tensorboard_dir: ""       # "": no TensorBoard logging
    checkpoint_every_s: 300.0
    overwrite_checkpoints: false
    max_observation_abs: 10000.0
    max_reward_abs: 10000.0
    max_message_bytes: 65536
    weights_key_file: ""
    max_updates_owed: 10000.0
    observation_size: 8
    action_low: [-1.0, -1.0]
    action_high: [1.0, 1.0]

/**/recorder:
  ros__parameters:
    output: ""                # "": flight_<date>_<time>.mcap in the working folder
    episodes: 0               # 0: record until Ctrl-C
