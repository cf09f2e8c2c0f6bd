# registry.yaml: the single source of what confounded_envs registers.
#
# tasks:       per base task, its short name (used in dataset IDs), its observation size, episode limit, the paper's PBRS
#              scales (beta, Table "SAC PBRS Scaling Factors") and the masks to register.
#              Each mask becomes the ID Confounded<base>-mask<dims joined by _>,
#              0-based indices into the base observation vector.
# checkpoints: per env ID and shaping method, a pretrained potential: the safetensors
#              weights path (relative to the confounded_envs package), its sha256 and
#              the sha256 of the JSON metadata beside it. Users add their own with a
#              registry file of the same shape (see README, "Checkpoint registry").
version: 1
tasks:
  Hopper-v5:
    name: hopper
    obs_dim: 11
    max_episode_steps: 1000
    beta: {causal: 0.1, cql: 0.1, trex: 1.0}
    masks:
      "1": torso angle
      "2": thigh joint angle
      "3": leg joint angle
      "5": torso x-velocity
      "7": torso angular velocity
      "5_6": torso x- and z-velocity
      "1_2_3_4": torso and all joint angles
      "7_8_9_10": torso and all joint angular velocities
  HalfCheetah-v5:
    name: halfcheetah
    obs_dim: 17
    max_episode_steps: 1000
    beta: {causal: 0.001, cql: 0.001, trex: 1.0}
    masks:
      "1": torso angle
      "3": back shin joint angle
      "8": torso x-velocity
  Walker2d-v5:
    name: walker2d
    obs_dim: 17
    max_episode_steps: 1000
    beta: {causal: 0.1, cql: 0.01, trex: 1.0}
    masks:
      "6": left leg (knee) joint angle
      "8": torso x-velocity
      "10": torso angular velocity
  Ant-v5:
    name: ant
    obs_dim: 105
    max_episode_steps: 1000
    beta: {causal: 0.001, cql: 0.001, trex: 1.0}
    masks:
      "13": torso x-velocity
      "16": torso angular velocity about x
  AdroitHandDoor-v1:
    name: door
    obs_dim: 39
    max_episode_steps: 200
    requires: gymnasium_robotics
    beta: {causal: 0.1, cql: 0.1, trex: 1.0}
    masks:
      "1": horizontal arm joint angle (ARRy)
  AdroitHandRelocate-v1:
    name: relocate
    obs_dim: 39
    max_episode_steps: 200
    requires: gymnasium_robotics
    beta: {causal: 0.1, cql: 0.1, trex: 1.0}
    masks:
      "36": x-distance from the ball to the target
checkpoints:
  ConfoundedHopper-v5-mask2:
    causal:
      metadata_sha256: 629cbf6463be94095d2430ace2a9caafbe57fe43505fd9797833b5a7875079bd
      path: checkpoints/ConfoundedHopper-v5-mask2/causal.safetensors
      sha256: 78ba6995176f97cc7f1e9ab130191ae399dad600109991190c09eb1349f7286f
    cql:
      metadata_sha256: e7781ed441c0943fb1ba84c9f1c4c3867fadbe4aa1d0e944d65d2d1abbda37fb
      path: checkpoints/ConfoundedHopper-v5-mask2/cql.safetensors
      sha256: 5a8ee328a9992bfdc0566ed3023ffc9c413f2d1274e7ea31663672d61bf72c1d
    trex:
      metadata_sha256: 640f4cd85cb748073e71cc4ecb463b8053f864fbd7c8bd65b2a0ede69ed2cef7
      path: checkpoints/ConfoundedHopper-v5-mask2/trex.safetensors
      sha256: be899cbed22fbcc93cb204c2501e3ebca18c6b51c4e1e1c986c49fd5c98d14a7
