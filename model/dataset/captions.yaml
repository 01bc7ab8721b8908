# Caption vocabulary for the Bandai corpus labels (content, style). Captions are assembled from these
# phrases by captions.py; several templates, synonyms and subjects per label. Models trained on them know
# these actions and styles only (not open vocabulary).
subjects: [a person, someone, a man, a woman, the person, a character]
templates:
  - "{subject} {action}{clause}."
  - "{adjective} {noun} {action}."
  - "{subject},{clause_front} {action}."
nouns: [person, man, woman, figure]
contents:
  walk: [walks forward, walks straight ahead, is walking forward, takes a few steps forward, walks ahead at a steady pace]
  walk-turn-left: [walks and turns left, walks forward then turns to the left, makes a left turn while walking, turns left as they walk]
  walk-turn-right: [walks and turns right, walks forward then turns to the right, makes a right turn while walking, turns right as they walk]
  run: [runs forward, is running straight ahead, jogs forward, runs ahead]
  dash: [dashes forward, sprints ahead, bursts into a sprint, runs forward at full speed]
  walk-back: [walks backwards, steps backward, is walking backwards]
  walk-left: [walks to the left, steps sideways to the left, moves to the left side]
  walk-right: [walks to the right, steps sideways to the right, moves to the right side]
  wave-both-hands: [waves both hands, waves with both arms, raises both hands and waves]
  wave-left-hand: [waves the left hand, waves with the left hand, raises the left hand and waves]
  wave-right-hand: [waves the right hand, waves with the right hand, raises the right hand and waves]
  raise-up-both-hands: [raises both hands, lifts both arms up, puts both hands up in the air]
  raise-up-left-hand: [raises the left hand, lifts the left arm up, puts the left hand up]
  raise-up-right-hand: [raises the right hand, lifts the right arm up, puts the right hand up]
  bow: [bows, takes a bow, bows politely]
  bye: [waves goodbye, says goodbye with a wave]
  byebye: [waves goodbye repeatedly, waves bye-bye]
  guide: [gestures to guide the way, points the way with an arm]
  call: [calls someone over, beckons with a hand]
  punch: [throws a punch, punches forward]
  slash: [slashes with an arm, makes a slashing motion]
  kick: [kicks, kicks forward with a leg]
  respond: [responds with a gesture, answers with a nod and a gesture]
  dance-short: [does a short dance, dances briefly]
  dance-long: [dances, performs a long dance]
  # The extra corpora's actions (configs/data/mix.yaml renames their labels to these keys); sided ones in
  # both sides, for the mirrored copies.
  squat: [does a squat, squats down and stands back up, bends the knees into a squat]
  hop: [hops on both feet, jumps up and down on both legs, does a small hop with both feet]
  jump: [jumps, jumps up, leaps into the air]
  jog: [jogs, jogs at an easy pace, runs slowly]
  jog-left-circle: [jogs in a circle to the left, jogs around in a leftward circle]
  jog-right-circle: [jogs in a circle to the right, jogs around in a rightward circle]
  kick-left-leg: [kicks forward with the left leg, does a front kick with the left foot]
  kick-right-leg: [kicks forward with the right leg, does a front kick with the right foot]
  lie-down: [lies down on the floor, gets down and lies on the ground]
  throw: [throws a ball, throws a basketball, makes a throwing motion]
  sneak: [sneaks forward, tiptoes forward stealthily, creeps ahead quietly]
  reach-up-right-hand: [reaches up high with the right hand, grabs something high up with the right hand]
  reach-up-left-hand: [reaches up high with the left hand, grabs something high up with the left hand]
  put-down-right-hand: [puts something down on the floor with the right hand, bends down and places an object on the floor with the right hand]
  put-down-left-hand: [puts something down on the floor with the left hand, bends down and places an object on the floor with the left hand]
  elbow-to-knee: [touches an elbow to the opposite knee, brings an elbow down to the opposite raised knee]
  arm-circles: [circles both arms backwards, rotates both arms backward in big circles]
  backflip: [does a backflip, flips backwards, performs a back somersault]
  sideflip: [does a side flip, flips sideways in the air]
  cartwheel: [does a cartwheel, turns a cartwheel]
  crawl: [crawls on hands and knees, crawls forward on all fours]
  roll: [rolls forward on the ground, does a forward roll]
  spin: [spins around, turns around on the spot]
  spin-kick: [does a spinning kick, spins and kicks]
  dance-spin: [dances and spins around, does a dance spin]
  get-up: [gets up from the ground, stands up from lying on the floor]
  zombie-walk: [walks like a zombie, shuffles forward like a zombie]
  sword-attack: [attacks with a sword, swings a sword at an opponent, strikes with a sword]
  counter-attack: [blocks and strikes back with a sword, counterattacks with a sword]
  dodge: [dodges to the side, jumps out of the way to dodge]
  fall: [falls to the ground, gets knocked down]
  guard: [stands on guard with a sword and shield, waits in a fighting stance]
  finishing-blow: [strikes a finishing blow with a sword, finishes off an opponent with a sword]
  shield-block: [blocks with a shield, raises a shield to block]
  sword-parry: [parries with a sword, deflects a blow with a sword]
  standoff: [circles an opponent in a fighting stance, faces off against an opponent]
  taunt: [taunts an opponent, roars and taunts]
  run-back: [runs backwards, runs backward quickly]
  run-left: [runs to the left, runs sideways to the left]
  run-right: [runs to the right, runs sideways to the right]
  turn-left: [turns to the left on the spot, turns around to the left]
  turn-right: [turns to the right on the spot, turns around to the right]
styles:
  # clause: after the action; clause_front: right after the subject; adjective: before the noun
  unstyled:   {clause: [""], clause_front: [""], adjective: [a]}  # sources without style labels
  normal:     {clause: ["", " normally", " in a normal way"], clause_front: [" calmly,"], adjective: [a, an ordinary]}
  active:     {clause: [" energetically", " in an active way", " with lots of energy"], clause_front: [" full of energy,"], adjective: [an energetic, an active, a lively]}
  elderly:    {clause: [" like an elderly person", " slowly like an old person", " in an elderly manner"], clause_front: [" stooped with age,"], adjective: [an elderly, an old, an aged]}
  exhausted:  {clause: [" in an exhausted way", " wearily", " as if exhausted"], clause_front: [" worn out,"], adjective: [an exhausted, a tired, a weary]}
  feminine:   {clause: [" in a feminine way", " with feminine grace", " gracefully"], clause_front: [" gracefully,"], adjective: [a graceful, an elegant]}
  masculine:  {clause: [" in a masculine way", " with a broad, masculine gait", " forcefully"], clause_front: [" with broad shoulders,"], adjective: [a masculine, a burly]}
  masculinity: {clause: [" in a masculine way", " forcefully"], clause_front: [" with broad shoulders,"], adjective: [a masculine, a burly]}
  youthful:   {clause: [" in a youthful way", " with youthful bounce", " cheerfully like a young person"], clause_front: [" youthfully,"], adjective: [a youthful, a young, a bouncy]}
  happy:      {clause: [" happily", " in a happy mood"], clause_front: [" smiling,"], adjective: [a happy, a cheerful]}
  sad:        {clause: [" sadly", " in a sad mood"], clause_front: [" downcast,"], adjective: [a sad, a gloomy]}
  angry:      {clause: [" angrily", " in an angry mood"], clause_front: [" furious,"], adjective: [an angry, a furious]}
  proud:      {clause: [" proudly", " with pride"], clause_front: [" chest out,"], adjective: [a proud, a confident]}
  not-confident: {clause: [" timidly", " without confidence"], clause_front: [" hesitantly,"], adjective: [a timid, an unsure]}
  childish:   {clause: [" like a child", " in a childish way"], clause_front: [" playfully,"], adjective: [a childish, a playful]}
  old:        {clause: [" like an old person", " slowly like an elderly person"], clause_front: [" stooped with age,"], adjective: [an old, an elderly]}
  tired:      {clause: [" tiredly", " as if tired"], clause_front: [" worn out,"], adjective: [a tired, a weary]}
  giant:      {clause: [" like a giant", " with heavy giant steps"], clause_front: [" heavily,"], adjective: [a giant, a huge]}
  chimpira:   {clause: [" with a swagger", " like a thug"], clause_front: [" swaggering,"], adjective: [a swaggering, a thuggish]}
  musical:    {clause: [" like in a musical", " theatrically"], clause_front: [" theatrically,"], adjective: [a theatrical, a showy]}

# Training-time paraphrases (configs/t2m/*.yaml `text_augmentation`): other wordings of the same labels, so
# the text-to-motion models learn the action rather than the corpus templates' exact words. They are never
# written into the dataset (its captions and the evaluator's stay the corpus ones above), and they share no
# word with the text-control prompts that the corpus captions do not already use
# (configs/eval/paraphrases.yaml; tests/test_captions.py checks it). Subjects, nouns and styles as above.
paraphrases:
  templates:
    - "{subject} {action}{clause}."
    - "{subject} {action}."
    - "{adjective} {noun} {action}."
    - "{subject},{clause_front} {action}."
    - "in this clip {subject} {action}{clause}."
    - "here {subject} {action}{clause}."
  contents:
    walk: [goes forward at a walk, moves forward one step after another, walks straight, advances forward, treads forward, marches forward, saunters forward, proceeds forward, wanders forward, keeps walking forward, goes for a walk]
    walk-turn-left: [walks and changes direction to the left, walks then curves to the left, takes a left while walking, walks in an arc to the left, walks forward and pivots left, walks and rotates toward the left, walks then goes left, walks forward and then faces left]
    walk-turn-right: [walks and changes direction to the right, walks then curves to the right, takes a right while walking, walks in an arc to the right, walks forward and pivots right, walks and rotates toward the right, walks then goes right, walks forward and then faces right]
    run: [goes forward at a jog, jogs ahead, starts running ahead, trots forward, runs straight, moves forward running, breaks into a run, runs a short distance forward, keeps running forward]
    dash: [bolts forward, charges ahead, runs as fast as they can, zooms forward at top speed, rushes forward flat out]
    walk-back: [backs up, walks in reverse, retreats backwards, backs away, moves backwards one step after another]
    walk-left: [sidesteps to the left, shuffles sideways to the left, moves leftward, walks sideways toward the left]
    walk-right: [sidesteps to the right, shuffles sideways to the right, moves rightward, walks sideways toward the right]
    wave-both-hands: [gives a big two-handed wave, waves with two hands, waves both hands back and forth, waves both arms from side to side, flaps both hands in a wave, keeps waving both hands]
    wave-left-hand: [gives a wave with the left hand, waves the left hand back and forth, moves the left hand from side to side in a wave, flaps the left hand in a wave, keeps waving the left hand, waves with one hand, the left]
    wave-right-hand: [gives a wave with the right hand, waves the right hand back and forth, moves the right hand from side to side in a wave, flaps the right hand in a wave, keeps waving the right hand, waves with one hand, the right]
    raise-up-both-hands: [holds both arms up, throws both hands up, raises both arms, brings both hands up, sticks both arms straight up, puts both arms up and lowers them]
    raise-up-left-hand: [holds the left hand up, raises the left arm, brings the left hand up, sticks the left arm straight up, puts the left arm up and lowers it, raises one hand, the left]
    raise-up-right-hand: [holds the right hand up, raises the right arm, brings the right hand up, sticks the right arm straight up, puts the right arm up and lowers it, raises one hand, the right]
    bow: [bends forward in a bow, gives a polite bow, bows deeply, bends at the waist to bow]
    bye: [waves farewell, bids farewell with a wave, gives a goodbye wave]
    byebye: [keeps waving goodbye, waves farewell again and again]
    guide: [shows the way with a hand, directs someone with a gesture, indicates the direction with an arm]
    call: [waves someone over, gestures for someone to come, summons someone with a hand]
    punch: [strikes with a fist, jabs forward, hits out with a fist]
    slash: [swipes with an arm, cuts sideways with an arm]
    kick: [delivers a kick, kicks out with a leg]
    respond: [reacts with a gesture, replies with a nod, nods and gestures in reply]
    dance-short: [dances for a moment, does a quick dance]
    dance-long: [dances for a while, performs a dance routine]
    squat: [lowers into a squat and rises, drops down into a crouch and comes back up, performs a knee bend]
    hop: [bounces on both feet, springs up off both feet, makes a little two-footed jump]
    jump: [springs up, hops up high, takes a jump]
    jog: [trots at an easy pace, runs at a gentle pace, goes for a light jog]
    jog-left-circle: [trots around in a circle to the left, runs a loop to the left]
    jog-right-circle: [trots around in a circle to the right, runs a loop to the right]
    kick-left-leg: [kicks out in front with the left leg, swings the left foot forward in a kick]
    kick-right-leg: [kicks out in front with the right leg, swings the right foot forward in a kick]
    lie-down: [lays down on the ground, gets down to lie flat on the floor]
    throw: [tosses a ball, hurls a ball high]
    sneak: [creeps forward, moves ahead on tiptoe, slinks forward]
    reach-up-right-hand: [lifts the right arm to grab something high, grasps at something up high with the right hand]
    reach-up-left-hand: [lifts the left arm to grab something high, grasps at something up high with the left hand]
    put-down-right-hand: [bends over and sets an object on the floor with the right hand, lowers something to the ground with the right hand]
    put-down-left-hand: [bends over and sets an object on the floor with the left hand, lowers something to the ground with the left hand]
    elbow-to-knee: [crunches an elbow to the opposite knee, lifts a knee to meet the opposite elbow]
    arm-circles: [swings both arms in backward circles, makes big backward arm circles]
    backflip: [flips over backwards, does a back flip]
    sideflip: [does a sideways flip, flips over to the side]
    cartwheel: [wheels over sideways on the hands, performs a cartwheel]
    crawl: [moves forward on all fours, creeps on hands and knees]
    roll: [tumbles forward on the floor, rolls over forwards]
    spin: [twirls around, rotates on the spot]
    spin-kick: [kicks while spinning around, twirls into a kick]
    dance-spin: [twirls while dancing, spins around in a dance]
    get-up: [rises from the floor, gets back up from the ground]
    zombie-walk: [lurches forward like a zombie, staggers ahead like a zombie]
    sword-attack: [slashes at an opponent with a sword, lunges with a sword]
    counter-attack: [parries and hits back with a sword, answers a blow with a sword strike]
    dodge: [ducks aside to avoid a blow, sidesteps out of the way]
    fall: [drops to the ground, is knocked off balance and falls]
    guard: [holds a sword and shield ready, stands ready for a fight]
    finishing-blow: [lands a final sword strike, finishes a fight with a sword blow]
    shield-block: [shields against a blow, holds up a shield to block]
    sword-parry: [fends off a blow with a sword, blocks a strike with a sword]
    standoff: [squares off against an opponent, circles a foe warily]
    taunt: [provokes an opponent, mocks a foe]
    run-back: [runs in reverse, jogs backwards]
    run-left: [jogs to the left, runs off to the left side]
    run-right: [jogs to the right, runs off to the right side]
    turn-left: [turns around to the left in place, pivots to the left]
    turn-right: [turns around to the right in place, pivots to the right]
