# Paraphrased prompts for `omniskel eval sources` (issue 23 §2): 3 wordings of our own for every action of the
# five-corpus mix (configs/data/mix.yaml), none of them a phrase of the caption templates or the training
# paraphrases of model/dataset/captions.yaml (tests/test_eval_sources.py checks it). Each evaluated clip is
# generated from one of its action's wordings, in turn, at the clip's length and on its skeletons.
actions:
  # Bandai (the current bundle's actions)
  walk:
    - somebody strides along at an unhurried pace
    - a person goes on foot in a straight line
    - the figure heads onward, stepping calmly
  run:
    - somebody runs flat out along a straight line
    - a person takes off running ahead
    - the figure moves along at a quick running pace
  walk-turn-left:
    - somebody strolls and then heads off toward the left
    - a person on foot swerves round to the left
    - the figure walks and veers left
  walk-turn-right:
    - somebody strolls and then heads off toward the right
    - a person on foot swerves round to the right
    - the figure walks and veers right
  raise-up-both-hands:
    - somebody lifts both arms high above the head
    - a person reaches both hands up to the sky
    - the figure stretches both arms overhead
  raise-up-left-hand:
    - somebody lifts the left arm high above the head
    - a person reaches the left hand up to the sky
    - the figure stretches the left arm overhead
  raise-up-right-hand:
    - somebody lifts the right arm high above the head
    - a person reaches the right hand up to the sky
    - the figure stretches the right arm overhead
  wave-both-hands:
    - somebody greets with both arms swaying in the air
    - a person signals hello using both hands
    - the figure waggles both hands high up
  wave-left-hand:
    - somebody greets with the left arm swaying in the air
    - a person signals hello using the left hand
    - the figure waggles the left hand high up
  wave-right-hand:
    - somebody greets with the right arm swaying in the air
    - a person signals hello using the right hand
    - the figure waggles the right hand high up
  # HDM05
  squat:
    - somebody sinks down on bent legs and straightens up again
    - a person crouches low and rises back to standing
    - the figure dips down with knees bent, then stands tall
  hop:
    - somebody bounds up with feet together
    - a person leaps off the floor from both feet, again and again
    - the figure springs in place on two feet
  jog:
    - somebody trots along at a relaxed pace
    - a person goes at a gentle run
    - the figure lopes forward easily
  jog-left-circle:
    - somebody trots round a loop bending to the left
    - a person runs gently around a circle, curving left
    - the figure lopes in a ring toward the left
  jog-right-circle:
    - somebody trots round a loop bending to the right
    - a person runs gently around a circle, curving right
    - the figure lopes in a ring toward the right
  kick-left-leg:
    - somebody thrusts the left foot out ahead
    - a person strikes forward with the left foot
    - the figure snaps the left leg forward in a kick
  kick-right-leg:
    - somebody thrusts the right foot out ahead
    - a person strikes forward with the right foot
    - the figure snaps the right leg forward in a kick
  lie-down:
    - somebody stretches out flat on the ground
    - a person gets down and reclines on the floor
    - the figure lowers the whole body to lie on its back
  throw:
    - somebody hurls a ball away overhand
    - a person pitches a ball with one arm
    - the figure flings a ball through the air
  sneak:
    - somebody creeps along quietly on tiptoe
    - a person slips ahead stealthily, crouched low
    - the figure steals forward without a sound
  reach-up-left-hand:
    - somebody stretches the left hand up to take something from a high shelf
    - a person grabs at an object overhead with the left hand
    - the figure reaches high above with the left arm to get something
  reach-up-right-hand:
    - somebody stretches the right hand up to take something from a high shelf
    - a person grabs at an object overhead with the right hand
    - the figure reaches high above with the right arm to get something
  put-down-left-hand:
    - somebody bends down to leave an object on the ground with the left hand
    - a person stoops and sets a thing down using the left hand
    - the figure crouches to place something low with the left hand
  put-down-right-hand:
    - somebody bends down to leave an object on the ground with the right hand
    - a person stoops and sets a thing down using the right hand
    - the figure crouches to place something low with the right hand
  elbow-to-knee:
    - somebody twists to bring an elbow onto the opposite knee
    - a person does crossover crunches, elbow meeting knee
    - the figure raises a knee and touches it with the opposite elbow
  arm-circles:
    - somebody swings both arms round in big backward loops
    - a person rotates the arms in wide circles behind the body
    - the figure windmills both arms backwards
  # DeepMimic and CMU (AMP)
  backflip:
    - somebody somersaults over backwards
    - a person leaps and turns a full circle backwards in the air
    - the figure throws a back somersault
  sideflip:
    - somebody leaps and turns over sideways in mid-air
    - a person does an aerial flip to the side
    - the figure somersaults sideways
  cartwheel:
    - somebody goes over sideways on hands and feet
    - a person wheels sideways, hands down, legs over the top
    - the figure turns sideways over its hands like a wheel
  crawl:
    - somebody creeps forward on all fours
    - a person moves along the floor on knees and hands
    - the figure goes forward crawling like a baby
  roll:
    - somebody tucks in and tumbles forward over the ground
    - a person does a somersault along the floor
    - the figure curls up and rolls ahead
  spin:
    - somebody turns a full circle in place
    - a person pirouettes on one spot
    - the figure whirls around once where it stands
  spin-kick:
    - somebody whirls around and lashes out with a leg
    - a person turns fast and kicks in the middle of the turn
    - the figure does a roundhouse kick with a full turn
  dance-spin:
    - somebody twirls around while dancing
    - a person dances and turns in a pirouette
    - the figure whirls on the spot in a dance
  dance-short:
    - somebody does a little dance
    - a person moves to music for a moment
    - the figure grooves briefly
  dance-long:
    - somebody keeps moving to music for a long time
    - a person moves rhythmically for a long time
    - the figure grooves through a whole routine
  get-up:
    - somebody rises to their feet from the ground
    - a person pushes off the floor and stands up
    - the figure climbs back up to standing after lying down
  zombie-walk:
    - somebody staggers along stiffly like the undead
    - a person lurches ahead with arms out like a zombie
    - the figure drags itself forward as a zombie would
  jump:
    - somebody leaps upward off the floor
    - a person springs high into the air once
    - the figure takes off in a big leap
  kick:
    - somebody lashes out with a foot
    - a person strikes with a leg
    - the figure boots something in front of it
  punch:
    - somebody hits out with a clenched fist
    - a person throws a fist forward
    - the figure strikes forward with a fist
  # ASE sword and shield
  sword-attack:
    - somebody swings a blade at an enemy
    - a person hacks at a foe with a sword
    - the figure lunges and strikes with its blade
  counter-attack:
    - somebody fends off a blow and hits back with a blade
    - a person blocks and then strikes back with a sword
    - the figure answers an attack with a sword strike of its own
  dodge:
    - somebody bobs out of the path of a blow
    - a person evades an attack with a quick sidestep
    - the figure leaps aside out of harm's way
  fall:
    - somebody collapses onto the floor
    - a person is struck down and tumbles to the ground
    - the figure topples over and lands on the floor
  guard:
    - somebody keeps a blade and shield raised in a fighting pose
    - a person waits alert with a shield up and a blade ready
    - the figure stands poised for combat with sword and shield
  finishing-blow:
    - somebody delivers a final deadly sword strike
    - a person ends a duel with one last blow of the blade
    - the figure finishes a foe with a decisive sword stroke
  shield-block:
    - somebody raises a shield against an incoming blow
    - a person stops a strike with a shield
    - the figure holds a shield up to take a hit
  sword-parry:
    - somebody turns aside an enemy blade with a sword
    - a person knocks away a strike with a blade
    - the figure wards off an attack with a sword
  standoff:
    - somebody edges around a foe, ready to fight
    - a person sizes up an opponent in a combat stance
    - the figure squares up to an enemy
  taunt:
    - somebody goads an enemy with a provoking gesture
    - a person jeers at a foe
    - the figure challenges an opponent mockingly
  run-back:
    - somebody backpedals at a run
    - a person retreats at a run, backwards
    - the figure hurries backward quickly
  run-left:
    - somebody runs sideways toward the left
    - a person dashes off leftward
    - the figure sprints to its left
  run-right:
    - somebody runs sideways toward the right
    - a person dashes off rightward
    - the figure sprints to its right
  turn-left:
    - somebody rotates on the spot to face left
    - a person swivels round to the left where they stand
    - the figure pivots in place toward the left
  turn-right:
    - somebody rotates on the spot to face right
    - a person swivels round to the right where they stand
    - the figure pivots in place toward the right
  walk-back:
    - somebody goes backwards on foot, slowly
    - a person retreats on foot, facing forward
    - the figure paces in reverse
  walk-left:
    - somebody side-steps toward the left
    - a person walks off toward their left side
    - the figure crosses to the left, stepping sideways
  walk-right:
    - somebody side-steps toward the right
    - a person walks off toward their right side
    - the figure crosses to the right, stepping sideways
