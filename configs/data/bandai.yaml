# SkeleMotion-style dataset from the Bandai Namco corpus (omniskel data build).
source: ../shared/data/bandai/bandai_bvh.tar.xz
rig: bandai                 # joint map: model/dataset/joint_maps/bandai.json
licence: "CC BY-NC 4.0: Bandai Namco Research Motion Dataset, Bandai Namco Entertainment Inc. Non-commercial."
seed: 1234
fps: 20                     # HumanML3D standard
min_seconds: 1.0            # shorter clips are dropped. HumanML3D uses 2 s, but 445 of the corpus's ~1,000
                            # raise-up-hand clips last 1–2 s: a 2 s floor would gut that action
max_frames: 196             # longer clips are split into windows of at most this many frames (9.8 s)
mirror: true                # add left/right mirrored copies (joints swapped, x negated, text swapped)
skeletons_per_motion: 4     # K random skeletons per motion, in addition to the corpus rig itself
captions_per_motion: 3
skeleton_distribution:
  # Each skeleton: body type, then global scale × per-bone scale (SAME-style ranges, method-notes §4).
  body_types:               # probability, global scale range, extra factor ranges by body part
    adult:  {p: 0.6,  global: [0.9, 1.1]}
    child:  {p: 0.2,  global: [0.55, 0.8], legs: [0.85, 1.0], head: [1.15, 1.5], arms: [0.9, 1.0]}
    tall:   {p: 0.2,  global: [1.08, 1.25], legs: [1.0, 1.1]}
  per_bone: [0.8, 1.2]      # independent factor per bone, the same for a left bone and its right twin
  asymmetry_probability: 0.2
  asymmetry: [0.95, 1.05]   # extra factor on right-side bones when asymmetric
