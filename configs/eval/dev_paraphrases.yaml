# Development prompts, in the format of paraphrases.yaml: for choosing between models and ways of conditioning
# on text, so that paraphrases.yaml stays a held-out measure of text control. Worded
# unlike the corpus captions, the training paraphrases (model/dataset/captions.yaml) and paraphrases.yaml: none
# of their words that the corpus and the paraphrases lack is in paraphrases.yaml (tests/test_dataset.py).
# Use (every number on `train` captions or these prompts, none on test):
#   omniskel eval t2m --split train --repeats 1 --paraphrases configs/eval/dev_paraphrases.yaml --out <dir>
actions:
  walk:
    - a person travels straight ahead, walking
    - someone trudges onward
    - the man steps forward steadily
    - a woman makes her way forward, one step at a time
  run:
    - someone goes running
    - a person speeds ahead quickly
    - the figure runs quickly onward
    - a man goes at a fast run
  walk-turn-left:
    - someone walks and makes for the left
    - a person walking changes course leftward
    - the figure walks and then rounds a corner to the left
  walk-turn-right:
    - someone walks and makes for the right
    - a person walking changes course rightward
    - the figure walks and then rounds a corner to the right
  raise-up-both-hands:
    - someone holds both hands straight up
    - a person puts both hands toward the ceiling
    - the figure hoists both arms upward
  raise-up-left-hand:
    - someone holds the left hand straight up
    - a person puts the left hand toward the ceiling
    - the figure hoists the left arm upward
  raise-up-right-hand:
    - someone holds the right hand straight up
    - a person puts the right hand toward the ceiling
    - the figure hoists the right arm upward
  wave-both-hands:
    - someone waves hi with both hands
    - a person shakes both hands in the air to say hi
    - the figure waves two arms at a friend
  wave-left-hand:
    - someone waves hi with the left hand
    - a person shakes the left hand in the air to say hi
    - the figure waves the left arm at a friend
  wave-right-hand:
    - someone waves hi with the right hand
    - a person shakes the right hand in the air to say hi
    - the figure waves the right arm at a friend
skeletons:
  default: {preset: default}
  child: {preset: child}
  tall_adult: {preset: tall_adult}
  asymmetric:
    preset: default
    bone_lengths: {left_knee: 0.332, left_ankle: 0.348, right_elbow: 0.292, right_wrist: 0.267, neck: 0.19}
