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
styles:
  # clause: after the action; clause_front: right after the subject; adjective: before the noun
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
