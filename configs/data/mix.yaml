# SkeleMotion-style dataset from five corpora (omniskel data build --config configs/data/mix.yaml).
# Each source: reader (model/dataset/readers), path, licence (into the dataset and model cards), weight,
# joint_map (a joint_maps/*.json file; none: map_rig by names), captions ("own" sentences, else "labels"),
# split ("own": the source's, else by clip; "by_clip"; "train": all of it, for actions with one clip each),
# labels (regular expression on the reader's label → action in model/dataset/captions.yaml; first match),
# exclude (regular expressions on clip names), min_seconds (instead of the build's). A .tar.xz path is unpacked once under OUT/sources/.
# Weights oversample the small corpora (17 minutes against Bandai's 3.9 hours); they are a starting choice,
# not a tuned result.
seed: 1234
fps: 20
min_seconds: 1.0
max_frames: 196
mirror: true
skeletons_per_motion: 4
captions_per_motion: 3
skeleton_distribution:      # as configs/data/bandai.yaml
  body_types:
    adult:  {p: 0.6,  global: [0.9, 1.1]}
    child:  {p: 0.2,  global: [0.55, 0.8], legs: [0.85, 1.0], head: [1.15, 1.5], arms: [0.9, 1.0]}
    tall:   {p: 0.2,  global: [1.08, 1.25], legs: [1.0, 1.1]}
  per_bone: [0.8, 1.2]
  asymmetry_probability: 0.2
  asymmetry: [0.95, 1.05]
sources:
  bandai:
    reader: bandai
    path: ../shared/data/bandai/bandai_bvh.tar.xz
    joint_map: bandai
    captions: labels
    weight: 1.0
    licence: "CC BY-NC 4.0: Bandai Namco Research Motion Dataset, Bandai Namco Entertainment Inc. Non-commercial."
  hdm05:
    reader: asf_amc
    path: ../shared/data/hdm05/hdm05.tar.xz
    captions: labels
    min_seconds: 0.5        # one hop, kick or elbow-to-knee lasts 0.5-1 s
    weight: 8.0
    licence: "CC BY-SA 3.0: The data used in this project was obtained from HDM05. M. Müller, T. Röder, M. Clausen, B. Eberhardt, B. Krüger, A. Weber: Documentation Mocap Database HDM05. Technical report, No. CG-2007-2, ISSN 1610-8892, Universität Bonn, June 2007."
    labels:
      depositFloorR: put-down-right-hand
      elbowToKnee: elbow-to-knee
      grabHighR: reach-up-right-hand
      hopBothLegs: hop
      jogLeftCircle: jog-left-circle
      kickLFront: kick-left-leg
      lieDownFloor: lie-down
      rotateArms: arm-circles
      sneak: sneak
      squat: squat
      throwBasketball: throw
  deepmimic:
    reader: deepmimic
    path: ../shared/data/deepmimic/deepmimic.tar.xz
    captions: labels
    split: train
    min_seconds: 0.5        # jog and run are single 0.8 s cycles
    weight: 20.0
    licence: "MIT (xbpeng/DeepMimic); per-clip capture source undocumented upstream."
    exclude: ["humanoid3d_backflip"]   # the same motion as amp_humanoid_backflip (the corpora's READMEs)
    labels:
      "^dance_(a|b)$": dance-short
      "^dance_spin$": dance-spin
      "^getup_": get-up
      "^spinkick$": spin-kick
      "^stealthy_walk$": sneak
      "^zombie_walk$": zombie-walk
  amp:
    reader: poselib
    path: ../shared/data/amp_cmu/amp_cmu.tar.xz
    captions: labels
    split: train
    weight: 20.0
    licence: "BSD-3-Clause (isaac-sim/IsaacGymEnvs), from CMU mocap: The data used in this project was obtained from mocap.cs.cmu.edu. The database was created with funding from NSF EIA-0196217."
    labels:
      "^dance$": dance-long
  ase:
    reader: poselib
    path: ../shared/data/ase_sword_shield/ase_sword_shield.tar.xz
    captions: labels
    split: by_clip
    weight: 5.0
    licence: "Reallusion, strictly for noncommercial use; NVIDIA License §3.3 (nv-tlabs/ASE): research or evaluation only. Non-commercial."
    labels:
      "^Atk_": sword-attack
      "^Counter_Atk": counter-attack
      "^Dodg": dodge
      "^Fall_": fall
      "^Idle_": guard
      "^Kill_": finishing-blow
      "^RunBackward": run-back
      "^RunForward": run
      "^RunLeft": run-left
      "^RunRight": run-right
      "^Shield_Block": shield-block
      "^Sword_Parry": sword-parry
      "^Standoff_": standoff
      "^Taunt_": taunt
      "^TurnLeft": turn-left
      "^TurnRight": turn-right
      "^WalkBackward": walk-back
      "^WalkForward": walk
      "^WalkLeft": walk-left
      "^WalkRight": walk-right
