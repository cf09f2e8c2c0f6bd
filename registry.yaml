# registry.yaml: the single source of what confounded_envs registers.
#
# tasks:       per base task, its short name (used in dataset IDs), its observation size, episode limit, the paper's PBRS
#              scales (beta, Table "SAC PBRS Scaling Factors") and the masks to register.
#              Each mask becomes the ID Confounded<base>-mask<dims joined by _>,
#              0-based indices into the base observation vector.
#              ref_scores: reference returns for D4RL-style normalised scores (random: a
#              uniform random policy; sac: full-state SAC at the evidence plan's budget),
#              each with its command, budget and date; written by
#              benchmarks/reference_scores.py.
#              datasets: the current version of the task's offline SAC level datasets
#              (confounded/<name>/<level>-v<version>) and how `python -m potentials.collect
#              --task <base>` makes them: each level is the behaviour SAC's snapshot at the
#              first episode end where the mean of its last 10 training returns reaches
#              the level's target; steps caps training. v1 (issue 21's remake): experts
#              near 40% of full-state SAC at 1M in public reports, medium at 1/3 and
#              simple at 1/10 of the way from the random policy's return to the expert's
#              (D4RL's "medium" is a third of its expert). v0, the fixed budgets of
#              5k-120k steps the packaged potentials were fitted on, is docs/datasets.md's.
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
    datasets: {version: 1, steps: 300000, target_returns: {simple: 145, medium: 445, expert: 1300}}
    masks:
      "1": torso angle
      "2": thigh joint angle
      "3": leg joint angle
      "5": torso x-velocity
      "7": torso angular velocity
      "5_6": torso x- and z-velocity
      "1_2_3_4": torso and all joint angles
      "7_8_9_10": torso and all joint angular velocities
    ref_scores:
      random:
        score: 16.6688
        budget: 100 episodes
        command: "python benchmarks/reference_scores.py random --tasks Hopper-v5 --episodes 100"
        date: "2026-12-18"
  HalfCheetah-v5:
    name: halfcheetah
    obs_dim: 17
    max_episode_steps: 1000
    beta: {causal: 0.001, cql: 0.001, trex: 1.0}
    datasets: {version: 1, steps: 400000, target_returns: {simple: 150, medium: 1150, expert: 4000}}
    masks:
      "1": torso angle
      "3": back shin joint angle
      "8": torso x-velocity
    ref_scores:
      random:
        score: -279.7103
        budget: 100 episodes
        command: "python benchmarks/reference_scores.py random --tasks HalfCheetah-v5 --episodes 100"
        date: "2026-12-18"
  Walker2d-v5:
    name: walker2d
    obs_dim: 17
    max_episode_steps: 1000
    beta: {causal: 0.1, cql: 0.01, trex: 1.0}
    datasets: {version: 1, steps: 700000, target_returns: {simple: 180, medium: 600, expert: 1800}}
    masks:
      "6": left leg (knee) joint angle
      "8": torso x-velocity
      "10": torso angular velocity
    ref_scores:
      random:
        score: 1.7700
        budget: 100 episodes
        command: "python benchmarks/reference_scores.py random --tasks Walker2d-v5 --episodes 100"
        date: "2026-12-18"
  Ant-v5:
    name: ant
    obs_dim: 105
    max_episode_steps: 1000
    beta: {causal: 0.001, cql: 0.001, trex: 1.0}
    datasets: {version: 1, steps: 700000, target_returns: {simple: 110, medium: 470, expert: 1500}}
    masks:
      "13": torso x-velocity
      "16": torso angular velocity about x
    ref_scores:
      random:
        score: -45.6618
        budget: 100 episodes
        command: "python benchmarks/reference_scores.py random --tasks Ant-v5 --episodes 100"
        date: "2026-12-18"
  AdroitHandDoor-v1:
    name: door
    obs_dim: 39
    max_episode_steps: 200
    requires: gymnasium_robotics
    beta: {causal: 0.1, cql: 0.1, trex: 1.0}
    masks:
      "1": horizontal arm joint angle (ARRy)
    ref_scores:
      random:
        score: -56.4325
        budget: 100 episodes
        command: "python benchmarks/reference_scores.py random --tasks AdroitHandDoor-v1 --episodes 100"
        date: "2026-12-18"
  AdroitHandRelocate-v1:
    name: relocate
    obs_dim: 39
    max_episode_steps: 200
    requires: gymnasium_robotics
    beta: {causal: 0.1, cql: 0.1, trex: 1.0}
    masks:
      "36": x-distance from the ball to the target
    ref_scores:
      random:
        score: -6.2788
        budget: 100 episodes
        command: "python benchmarks/reference_scores.py random --tasks AdroitHandRelocate-v1 --episodes 100"
        date: "2026-12-18"
checkpoints:
  ConfoundedAnt-v5-mask13:
    causal:
      metadata_sha256: b24099b77c7d79f706830d09153938776893e7d7d2cc874090f04599442ddc30
      path: pretrained/ConfoundedAnt-v5-mask13/causal.safetensors
      sha256: d84b9b9f4cf0a29e3066c4e35527bea6fc06b6217009bdeba9f8003b8cf16fc1
    cql:
      metadata_sha256: 1d87189f949b727dd07ff2e55cdecf55ba2ff28eab994a0124fee7f21a12d000
      path: pretrained/ConfoundedAnt-v5-mask13/cql.safetensors
      sha256: 28555c393be1a26cb3ba0e4c9fb6e9f2c8b0ba771a4b651d8f544b963b9f83d7
    trex:
      metadata_sha256: 4f73b71b0d9b97af76f787b5a062dd5994317fe0facf1bc4031175a33236d87a
      path: pretrained/ConfoundedAnt-v5-mask13/trex.safetensors
      sha256: 48bdc659c86c7867785440e75a8ccb0931fbc9ce61a4dfc7eae4e773d01a27c7
  ConfoundedAnt-v5-mask16:
    causal:
      metadata_sha256: 02e9262905e1490e4da19bbb5010789876fdb9d58b29c02a3dd0fbfda8733ef9
      path: pretrained/ConfoundedAnt-v5-mask16/causal.safetensors
      sha256: 3455dda219256d4f87434214a9e3c9896da5c87ada66944d9422f3a0b92752fb
    cql:
      metadata_sha256: 79afc948e8862d0086464e080011f29f7098c12a6a6479589ceef7c21fee1a49
      path: pretrained/ConfoundedAnt-v5-mask16/cql.safetensors
      sha256: 0390466e761598d460c82a247f594bc1b7c350ccfc877abdce76744db7dad30d
    trex:
      metadata_sha256: af180c7ad64a0e90fb67208c0fde207a645041bfcc747fef779de22de7842454
      path: pretrained/ConfoundedAnt-v5-mask16/trex.safetensors
      sha256: 43abfb0b1ce9137f50f701140d565d78e739a1cf1df8edda11e77f9ad6ca61f8
  ConfoundedHalfCheetah-v5-mask1:
    causal:
      metadata_sha256: f37282bee9b8fe32d21c75264bdd284da63d003180f6409773ea8867c0d8a231
      path: pretrained/ConfoundedHalfCheetah-v5-mask1/causal.safetensors
      sha256: 124342cbbfa468082f17b7ec08a37bd83279221b066f67cdd480ceb8e9115594
    cql:
      metadata_sha256: 5293219dc6ec49a65319370a9ea74fb9c8451993553a5f293809a0ce370b9621
      path: pretrained/ConfoundedHalfCheetah-v5-mask1/cql.safetensors
      sha256: 514abc53adbc2303cd77ed4bd0c1a426ebe86478fd4dbf0987197db26f29589c
    trex:
      metadata_sha256: 22f63af34c32abd5de3b7a100d9c62eecc637c0615749e3f10a252f65a09adce
      path: pretrained/ConfoundedHalfCheetah-v5-mask1/trex.safetensors
      sha256: f02aea164e2db2213457c729ba609fe777396e0e4e0a22b6ebd4202de1c29ac5
  ConfoundedHalfCheetah-v5-mask3:
    causal:
      metadata_sha256: bf4b5bf03e5634fb999cd57768adb104d4ddd41387ec76e8cd1814d1d65e877d
      path: pretrained/ConfoundedHalfCheetah-v5-mask3/causal.safetensors
      sha256: a049249809a013766d3791b78538b8d9152ba1c8a28e19b041f5dd9652f7ca6a
    cql:
      metadata_sha256: 0d96711c073e88e1dc4bd1d9c154bf76ca15df0e2037d9da3ed7fd3ea32f236d
      path: pretrained/ConfoundedHalfCheetah-v5-mask3/cql.safetensors
      sha256: e5f9c65ad24ccd8d746a6010dda3de2c1207adb10c9a500f2f0c337eb95fe274
    trex:
      metadata_sha256: 54c981034515f16b8394eedfb05a4e23bbaf909c5b8de4b0f59d995ca26976ed
      path: pretrained/ConfoundedHalfCheetah-v5-mask3/trex.safetensors
      sha256: ce1a0e120799f8469e8dad3de273a8949146ad6af3bde77b97c076a41e4076e7
  ConfoundedHalfCheetah-v5-mask8:
    causal:
      metadata_sha256: 7ef3aebefa5b86606a9d544c9d94f4f978a02f87442ba6a41baea308f4105fd3
      path: pretrained/ConfoundedHalfCheetah-v5-mask8/causal.safetensors
      sha256: 107c35a7a0038251d165eb66844694581eb7ca03643f230998d10f0c9693ba4d
    cql:
      metadata_sha256: b899df6f34fb1c8d416adb61a818023551513140ca9cf78508c542c639cb6131
      path: pretrained/ConfoundedHalfCheetah-v5-mask8/cql.safetensors
      sha256: ae5c3f8ffbcbea6eaf1dc11eba39fa6d57cdfc90a5bfdab33876fd60bb9ac60b
    trex:
      metadata_sha256: abfd89de44eb386daa3eab075f1c19edde0c78bbdd6d56108b2044132f4dd0f1
      path: pretrained/ConfoundedHalfCheetah-v5-mask8/trex.safetensors
      sha256: e4fbd67db97515cebd80214eae93698f88c44db32af813aa0ec80d1922cb411d
  ConfoundedHopper-v5-mask1:
    causal:
      metadata_sha256: 9bc7f6afac7a9dff2a9d0e93dc364c30f5c472d08d70664b19c556c953b50ea5
      path: pretrained/ConfoundedHopper-v5-mask1/causal.safetensors
      sha256: e4162b8466eebabc2224409779990be7eae9abe774095478ed00012af0b4b398
    cql:
      metadata_sha256: d7fbf913512aa6e2b02676a875b625a69e47f1d38709b600869aa1945016e4cf
      path: pretrained/ConfoundedHopper-v5-mask1/cql.safetensors
      sha256: dd9333794a42f80b258366f7c3c2799904618643624e41a7449390f004ef3d67
    trex:
      metadata_sha256: d2ed738954870bd3578c659ed3f3e4b2d4269071aa929e25941dcb27d5e41953
      path: pretrained/ConfoundedHopper-v5-mask1/trex.safetensors
      sha256: edb4cd6fa9d59e816d524d1ecd4741e33aef0a3fb1cd43bfc6299902d8fb2bd6
  ConfoundedHopper-v5-mask1_2_3_4:
    causal:
      metadata_sha256: 6d8306cb280c4999b1d4fd3affdfee03a05da61687054077b573907c0f75dc97
      path: pretrained/ConfoundedHopper-v5-mask1_2_3_4/causal.safetensors
      sha256: cad52b5d777399ee3dcc9c089f71cdc00ffb89261cefa04afd0478e106cd7b83
    cql:
      metadata_sha256: 642bbd6ba6f649408de6600e5b72d6f1c9ef59213c9cc70b3af98e0cc43098f1
      path: pretrained/ConfoundedHopper-v5-mask1_2_3_4/cql.safetensors
      sha256: bea134d3e8dfa6a0da45764822051906aa726e173d42dfec44db5d490e573069
    trex:
      metadata_sha256: 6bcb80530d932ac61968ba7794b78d3668aeaf0794fbf9a5fb06583ad963581b
      path: pretrained/ConfoundedHopper-v5-mask1_2_3_4/trex.safetensors
      sha256: b7fbb33b475606fb10a499543aa7702dff2b0a067d5df919c2af9aa0dc7a9329
  ConfoundedHopper-v5-mask2:
    causal:
      metadata_sha256: faea8328b79dc3112d1dff464a0d11e285849f0308bca3215bcc66ba4648d4c8
      path: pretrained/ConfoundedHopper-v5-mask2/causal.safetensors
      sha256: 78ba6995176f97cc7f1e9ab130191ae399dad600109991190c09eb1349f7286f
    cql:
      metadata_sha256: e7781ed441c0943fb1ba84c9f1c4c3867fadbe4aa1d0e944d65d2d1abbda37fb
      path: pretrained/ConfoundedHopper-v5-mask2/cql.safetensors
      sha256: 5a8ee328a9992bfdc0566ed3023ffc9c413f2d1274e7ea31663672d61bf72c1d
    trex:
      metadata_sha256: 640f4cd85cb748073e71cc4ecb463b8053f864fbd7c8bd65b2a0ede69ed2cef7
      path: pretrained/ConfoundedHopper-v5-mask2/trex.safetensors
      sha256: be899cbed22fbcc93cb204c2501e3ebca18c6b51c4e1e1c986c49fd5c98d14a7
  ConfoundedHopper-v5-mask3:
    causal:
      metadata_sha256: 8a37e8ea8c3ff26efd7a1abc726aab07ae979e90597fbc5769276f82affef979
      path: pretrained/ConfoundedHopper-v5-mask3/causal.safetensors
      sha256: 55092d92443d505ba183c4f04541262c597914ba0b9af5a1e1d24394ddb46987
    cql:
      metadata_sha256: 8120c344771dc761edc76f67aa67be424459c0a8cdd8790b6f10719dd00feb52
      path: pretrained/ConfoundedHopper-v5-mask3/cql.safetensors
      sha256: 7af1ee2a7add5961bd984f21b41d9a6d53e053391abbc9d7513726a4a24e1dfb
    trex:
      metadata_sha256: caacff3e7f3b1dc7edf04637267908dcb706ab94894ec3aa245b9241f0ec7581
      path: pretrained/ConfoundedHopper-v5-mask3/trex.safetensors
      sha256: eb64c31cd78e288cca002ba5ec93a114bf7468585a89fa17465b44ef5e964ccf
  ConfoundedHopper-v5-mask5:
    causal:
      metadata_sha256: 9e70ee07cc4e37f064681d124f1168bd294248840917b737b063c938dcc18a38
      path: pretrained/ConfoundedHopper-v5-mask5/causal.safetensors
      sha256: 601243d58d7d500cba24bb8b5c5323e9589ca855f9565bce57965138402d777f
    cql:
      metadata_sha256: 087d9049cb6d170fdedd5af5a7fa3dd36fab018e3abaf88a2e48d9079ffe3624
      path: pretrained/ConfoundedHopper-v5-mask5/cql.safetensors
      sha256: a1f6ae9c5f6a9799f6030868fb3f418f76cd44876358373062446ad013a18651
    trex:
      metadata_sha256: 1c969b0dc52b4c97a933efd60b7a1cb5135b8d048edea7a2e4cff791edcab9e2
      path: pretrained/ConfoundedHopper-v5-mask5/trex.safetensors
      sha256: 2fb78992313ff04a9f1b4b5281a6e5d7dc3fab136a77ab544101e88cb4fcb1da
  ConfoundedHopper-v5-mask5_6:
    causal:
      metadata_sha256: 1780f3d3b887a6c25a616b6676b6d7adf378f8de7e0e3771384019d550dc9414
      path: pretrained/ConfoundedHopper-v5-mask5_6/causal.safetensors
      sha256: 78e732ca17516ac3c3cd73bf01b63626e28949a13c1c33fa0aa860cc3b4bb7a0
    cql:
      metadata_sha256: 3d742970ee0198915e8e9c707bda931a16efbc07cb8d4d4ef3976889983bdc17
      path: pretrained/ConfoundedHopper-v5-mask5_6/cql.safetensors
      sha256: 3e1ed1abdc0101e19d1c1daa24c229e4b91561acf631d09ed118ac21b6ad902c
    trex:
      metadata_sha256: 464aeb81e202271493dfe4f7eb940aef9b3637bb242fe9b73b496e55f14e8914
      path: pretrained/ConfoundedHopper-v5-mask5_6/trex.safetensors
      sha256: fea4307f53cd3eab972cd4501fd7a767734e64fb84cb51f9547eb043c170e415
  ConfoundedHopper-v5-mask7:
    causal:
      metadata_sha256: b28b013ebff2d3ab0c1072faab798cb8af0e2bc32616a3449628047facdf97ac
      path: pretrained/ConfoundedHopper-v5-mask7/causal.safetensors
      sha256: c2625915d147ee38365fc800d969ae5bef779ac72730ce156319bdd921a9fbf6
    cql:
      metadata_sha256: 9563225612712e8bb87cb7d0c7bd28ee5e5243ffee445c6cddfd156f63d6d5a4
      path: pretrained/ConfoundedHopper-v5-mask7/cql.safetensors
      sha256: 2862c7984e90e68369d810c4bbb6f48a1b695e39c44faede77d0b23e5edd756c
    trex:
      metadata_sha256: df06d3e0be75ebd28e632f9aadacb59d81bb8769c0a4f4e3845ba90ff5bed21c
      path: pretrained/ConfoundedHopper-v5-mask7/trex.safetensors
      sha256: c3d0d152dd3ffd3724672a0a9e9204faf17f4e14ce5d96708f8caa5a7135a9a6
  ConfoundedHopper-v5-mask7_8_9_10:
    causal:
      metadata_sha256: fcf2c3d540b96ce8d03f20b1034562354b57400ab6067d8283a8789cd758db9d
      path: pretrained/ConfoundedHopper-v5-mask7_8_9_10/causal.safetensors
      sha256: 24a1289370a270fefbda801f6c8b8a674d95a69338dbb8998f145289baf31fd8
    cql:
      metadata_sha256: ce6a16f6b3b8c625a04809e8943390289f25d5110b5f870554d03db87cad79b5
      path: pretrained/ConfoundedHopper-v5-mask7_8_9_10/cql.safetensors
      sha256: 61ea1ec5f56dcff4368c40a482ecf5009c5ccd2b2fbacbb6c75e110c1a778122
    trex:
      metadata_sha256: fa0b9e06422553c56b990e926893156dda4e2b75687d5c5947e52b5a8b12ad9c
      path: pretrained/ConfoundedHopper-v5-mask7_8_9_10/trex.safetensors
      sha256: 2b15821a0fd0757a2dd2c99016e3cc11baf989fd5a3b176ff8733a56209d5b97
  ConfoundedWalker2d-v5-mask10:
    causal:
      metadata_sha256: bf25c5c96400c19008692441dfcf3355ea4c509610cf090d5c68ec216e8147b9
      path: pretrained/ConfoundedWalker2d-v5-mask10/causal.safetensors
      sha256: 6e2aa5018aaf8154e7fbcd35a06a0938336b73fb5b888637458612034c79ec93
    cql:
      metadata_sha256: f194797f00eaa8b2162e9ecf8d9f804951e14eb69bc25198c396b8da60d63781
      path: pretrained/ConfoundedWalker2d-v5-mask10/cql.safetensors
      sha256: 72e857f4816c558d9449e53486955368beecb150a00c50612e11c6165b86b941
    trex:
      metadata_sha256: 26d80e602c3e12756b641ffae873cb937504cf18a42375d9e12916e142f593bd
      path: pretrained/ConfoundedWalker2d-v5-mask10/trex.safetensors
      sha256: 810f2ab7c829ef61322102eabf5e53365b03c839acedd0410e69573dda937159
  ConfoundedWalker2d-v5-mask6:
    causal:
      metadata_sha256: 4a148ec65f185df3b41009fcefea2782a9877b74296b3c5c4cd129ecb80439e7
      path: pretrained/ConfoundedWalker2d-v5-mask6/causal.safetensors
      sha256: d59c8ee1976e1ce3611119364a3215e034d04517863310ed47c05a1625d95751
    cql:
      metadata_sha256: 498f2ca081f3afa2b80e65a43dd1f7013a2deebccc97a46b4691dc2501c5ce1e
      path: pretrained/ConfoundedWalker2d-v5-mask6/cql.safetensors
      sha256: 99b6e72f01456fba045566388979dd89fbb8418a07a9a166c1499fb6708028fe
    trex:
      metadata_sha256: 15ca3ce81ed422c76f4b0e43563cda7ae2e94d35174750f0a650df3689de6710
      path: pretrained/ConfoundedWalker2d-v5-mask6/trex.safetensors
      sha256: b2cec20aaff1e81938a09deaac02e5cf9103efe77a63bc6211e22fdae0668517
  ConfoundedWalker2d-v5-mask8:
    causal:
      metadata_sha256: 91ee31aec3809de1e136a83bd9f83060bf4aeb5f9dbd16ec23416221ec8ed659
      path: pretrained/ConfoundedWalker2d-v5-mask8/causal.safetensors
      sha256: 4680ef4ae4cca2f0316c5e25c308451de8e149fdc5190e56018b0835b695f749
    cql:
      metadata_sha256: 66b0a05cc914bf853b7bf8b81c236011a53b9c5f2bea0f96e1f05a0ba1f8feb8
      path: pretrained/ConfoundedWalker2d-v5-mask8/cql.safetensors
      sha256: 6ba68b55c1a868eafb7c4e672be27343a796f829fe92351e349fcb01fb9d78e6
    trex:
      metadata_sha256: e8d402343091c659733423924348b695fad0cdcbbc35614b590b5ca180820022
      path: pretrained/ConfoundedWalker2d-v5-mask8/trex.safetensors
      sha256: eb794db700587e4fd99397820a0f2eed1091576fbfcd1c9fb710b8f338d04196
