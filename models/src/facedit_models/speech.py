"""The procedural speech layer: random English text -> phonemes -> visemes -> coarticulated ARKit curves.

Real continuous speech is ~20 s of the training data, so this module writes more, on the rig:

1. **Text**: random sentences from a small built-in lexicon (ARPAbet, CMUdict style, with stress);
   words outside it go through simple letter-to-sound rules (`word_to_phonemes`).
2. **Phonemes with durations**: inherent durations (Klatt's table, scaled to connected speech),
   stress, phrase-final lengthening, a per-take speaking rate and pauses between phrases.
3. **Viseme targets** in ARKit weights per phoneme (`VISEMES`), in articulatory groups (jaw,
   rounding, spreading, lower lip, upper lip, press, closure).
4. **Coarticulation** by dominance-function blending (Cohen & Massaro 1993): each segment has, per
   group, a dominance alpha * exp(-(max(0, |t - centre| - plateau) / width)); a channel's curve is
   the dominance-weighted mean of the targets. Bilabials dominate the closure group strongly and
   sharply, alveolars and velars barely touch the lips (so lips anticipate the next vowel's rounding).
5. **Lip closure on the rig**: the closure group gives a per-frame closure strength kappa; closing
   weights (lower-lip shrug and roll first, as real captures close, then mouthClose) are solved on
   the rig (`close_lips`) so that the inner-lip gap reaches the take's closed gap (0.02-0.12 cm)
   where kappa = 1, whatever the jaw and lip style do. M/B/P therefore really close the lips.
6. **Style per take**: jaw and lip amplitude, rate, left/right asymmetry, a slowly varying smile
   bias, articulation precision, a rest pose taken from a real take, and (70% of takes) the real
   segment's slow lower-face expression (smile, frown, dimple, cheek, sneer) at 0.2-0.8.
7. **Upper face and head** from random segments of the given real (train) takes, eyeBlink replaced by
   the segment's lid baseline plus blinks drawn from `fit_blink_stats` of those takes.

Everything is tagged kind PROCEDURAL and is deterministic for a seed. For reports: `describe`
(closure rate, opening distribution, blink rate, ... per kind), `describe_transfer` (how close a
kind's controls -> weights relation is to real captures), `report()` / `python -m
facedit_models.speech` (the comparison table). `with_real_upper_face` fills mouth-only takes.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from scipy import ndimage, signal

from .arkit import CHANNEL_INDEX, CHANNELS, CONTROLS, REGION_OUTPUTS, ROTATIONS, mirror_name
from .data import PROCEDURAL, Take
from .rig import Rig

GENERATOR = "facedit_models.speech (procedural speech layer, v1)"
MIN_TAKE_S, MAX_TAKE_S = 10.0, 40.0

# ----------------------------------------------------------------------------------------------
# 1. Text: lexicon and letter-to-sound rules
# ----------------------------------------------------------------------------------------------

# word -> ARPAbet (CMUdict style: vowels carry stress 0/1/2). Function words (irregular and
# frequent), then a few hundred content words covering every phoneme.
_FUNCTION_TEXT = """
a AH0|the DH AH0|an AE1 N|and AE1 N D|of AH1 V|to T UW1|in IH1 N|is IH1 Z|it IH1 T|that DH AE1 T
was W AA1 Z|he HH IY1|she SH IY1|for F AO1 R|on AA1 N|are AA1 R|with W IH1 DH|as AE1 Z|his HH IH1 Z
they DH EY1|be B IY1|at AE1 T|one W AH1 N|have HH AE1 V|this DH IH1 S|from F R AH1 M|or AO1 R
had HH AE1 D|by B AY1|but B AH1 T|what W AH1 T|some S AH1 M|we W IY1|can K AE1 N|out AW1 T
other AH1 DH ER0|were W ER1|all AO1 L|there DH EH1 R|when W EH1 N|up AH1 P|use Y UW1 Z
your Y AO1 R|how HH AW1|said S EH1 D|each IY1 CH|which W IH1 CH|do D UW1|their DH EH1 R
if IH1 F|will W IH1 L|about AH0 B AW1 T|many M EH1 N IY0|then DH EH1 N|them DH EH1 M|would W UH1 D
so S OW1|these DH IY1 Z|her HH ER1|see S IY1|him HH IH1 M|two T UW1|more M AO1 R|no N OW1
my M AY1|than DH AE1 N|been B IH1 N|who HH UW1|now N AW1|people P IY1 P AH0 L|could K UH1 D
my M AY1|very V EH1 R IY0|you Y UW1|i AY1|me M IY1|not N AA1 T|just JH AH1 S T|because B IH0 K AO1 Z
maybe M EY1 B IY0|really R IH1 L IY0|here HH IY1 R|where W EH1 R|why W AY1|yes Y EH1 S|okay OW1 K EY1
"""
_CONTENT_TEXT = """
water W AO1 T ER0|mother M AH1 DH ER0|father F AA1 DH ER0|people P IY1 P AH0 L|morning M AO1 R N IH0 NG
thank TH AE1 NG K|think TH IH1 NG K|thought TH AO1 T|through TH R UW1|three TH R IY1|thing TH IH1 NG
good G UH1 D|book B UH1 K|look L UH1 K|food F UW1 D|blue B L UW1|moon M UW1 N|move M UW1 V
room R UW1 M|school S K UW1 L|truth T R UW1 TH|soon S UW1 N|shoe SH UW1|choose CH UW1 Z
bread B R EH1 D|bed B EH1 D|red R EH1 D|head HH EH1 D|ten T EH1 N|seven S EH1 V AH0 N|friend F R EH1 N D
cat K AE1 T|man M AE1 N|hand HH AE1 N D|bad B AE1 D|happy HH AE1 P IY0|apple AE1 P AH0 L|map M AE1 P
father F AA1 DH ER0|car K AA1 R|park P AA1 R K|heart HH AA1 R T|calm K AA1 M|hot HH AA1 T|stop S T AA1 P
dog D AO1 G|long L AO1 NG|walk W AO1 K|talk T AO1 K|ball B AO1 L|small S M AO1 L|call K AO1 L
cup K AH1 P|love L AH1 V|money M AH1 N IY0|mother M AH1 DH ER0|come K AH1 M|number N AH1 M B ER0
bird B ER1 D|word W ER1 D|work W ER1 K|learn L ER1 N|world W ER1 L D|person P ER1 S AH0 N|first F ER1 S T
see S IY1|tree T R IY1|green G R IY1 N|please P L IY1 Z|speak S P IY1 K|people P IY1 P AH0 L|beach B IY1 CH
sit S IH1 T|big B IH1 G|fish F IH1 SH|milk M IH1 L K|little L IH1 T AH0 L|window W IH1 N D OW0|finish F IH1 N IH0 SH
day D EY1|name N EY1 M|make M EY1 K|play P L EY1|rain R EY1 N|paper P EY1 P ER0|baby B EY1 B IY0|wait W EY1 T
time T AY1 M|light L AY1 T|night N AY1 T|five F AY1 V|my M AY1|right R AY1 T|like L AY1 K|price P R AY1 S
go G OW1|home HH OW1 M|road R OW1 D|open OW1 P AH0 N|phone F OW1 N|boat B OW1 T|slow S L OW1|know N OW1
house HH AW1 S|mouth M AW1 TH|brown B R AW1 N|town T AW1 N|flower F L AW1 ER0|found F AW1 N D|about AH0 B AW1 T
boy B OY1|voice V OY1 S|choice CH OY1 S|enjoy EH0 N JH OY1|point P OY1 N T|noise N OY1 Z
measure M EH1 ZH ER0|vision V IH1 ZH AH0 N|usual Y UW1 ZH UW0 AH0 L|garage G ER0 AA1 ZH|pleasure P L EH1 ZH ER0
judge JH AH1 JH|jump JH AH1 M P|change CH EY1 N JH|church CH ER1 CH|cheese CH IY1 Z|chair CH EH1 R|june JH UW1 N
sharp SH AA1 R P|show SH OW1|wish W IH1 SH|station S T EY1 SH AH0 N|ocean OW1 SH AH0 N|sugar SH UH1 G ER0
yellow Y EH1 L OW0|young Y AH1 NG|year Y IH1 R|music M Y UW1 Z IH0 K|view V Y UW1|few F Y UW1
evening IY1 V N IH0 NG|every EH1 V ER0 IY0|over OW1 V ER0|never N EH1 V ER0|river R IH1 V ER0|value V AE1 L Y UW0
perfect P ER1 F IH0 K T|problem P R AA1 B L AH0 M|possible P AA1 S AH0 B AH0 L|probably P R AA1 B AH0 B L IY0
remember R IH0 M EH1 M B ER0|member M EH1 M B ER0|simple S IH1 M P AH0 L|example IH0 G Z AE1 M P AH0 L
important IH0 M P AO1 R T AH0 N T|family F AE1 M AH0 L IY0|summer S AH1 M ER0|symbol S IH1 M B AH0 L
hello HH AH0 L OW1|goodbye G UH2 D B AY1|thanks TH AE1 NG K S|sorry S AA1 R IY0|welcome W EH1 L K AH0 M
question K W EH1 S CH AH0 N|answer AE1 N S ER0|letter L EH1 T ER0|picture P IH1 K CH ER0|computer K AH0 M P Y UW1 T ER0
animation AE2 N AH0 M EY1 SH AH0 N|face F EY1 S|smile S M AY1 L|eyes AY1 Z|lips L IH1 P S|voice V OY1 S
morning M AO1 R N IH0 NG|afternoon AE2 F T ER0 N UW1 N|tomorrow T AH0 M AA1 R OW2|yesterday Y EH1 S T ER0 D EY2
together T AH0 G EH1 DH ER0|weather W EH1 DH ER0|brother B R AH1 DH ER0|another AH0 N AH1 DH ER0
beautiful B Y UW1 T AH0 F AH0 L|wonderful W AH1 N D ER0 F AH0 L|breakfast B R EH1 K F AH0 S T|bubble B AH1 B AH0 L
maybe M EY1 B IY0|umbrella AH0 M B R EH1 L AH0|pumpkin P AH1 M P K IH0 N|puppy P AH1 P IY0|mumble M AH1 M B AH0 L
five F AY1 V|four F AO1 R|six S IH1 K S|eight EY1 T|nine N AY1 N|hundred HH AH1 N D R AH0 D|million M IH1 L Y AH0 N
fast F AE1 S T|before B IH0 F AO1 R|after AE1 F T ER0|office AO1 F AH0 S|coffee K AA1 F IY0|off AO1 F|laugh L AE1 F
above AH0 B AH1 V|give G IH1 V|live L IH1 V|have HH AE1 V|leave L IY1 V|wave W EY1 V|vowel V AW1 AH0 L
"""

# Letter-to-sound rules for words outside the lexicon: longest grapheme first, no context beyond
# a silent final e. Good enough for plausible phoneme statistics, not for real pronunciation.
_LTS_RULES: tuple[tuple[str, tuple[str, ...]], ...] = tuple(
    (g, tuple(p.split()))
    for g, p in (
        ("tion", "SH AH0 N"), ("sion", "ZH AH0 N"), ("ough", "AO1"), ("augh", "AO1"), ("eigh", "EY1"),
        ("igh", "AY1"), ("tch", "CH"), ("dge", "JH"), ("sch", "S K"), ("ck", "K"), ("ch", "CH"),
        ("sh", "SH"), ("th", "TH"), ("ph", "F"), ("wh", "W"), ("ng", "NG"), ("qu", "K W"),
        ("kn", "N"), ("wr", "R"), ("ee", "IY1"), ("ea", "IY1"), ("oo", "UW1"), ("ou", "AW1"),
        ("ow", "OW1"), ("oi", "OY1"), ("oy", "OY1"), ("ai", "EY1"), ("ay", "EY1"), ("au", "AO1"),
        ("aw", "AO1"), ("ew", "UW1"), ("ie", "IY1"), ("er", "ER0"), ("ar", "AA1 R"), ("or", "AO1 R"),
        ("ir", "ER1"), ("ur", "ER1"), ("ll", "L"), ("ss", "S"), ("tt", "T"), ("pp", "P"), ("bb", "B"),
        ("mm", "M"), ("nn", "N"), ("ff", "F"), ("dd", "D"), ("gg", "G"), ("rr", "R"), ("zz", "Z"),
        ("a", "AE1"), ("e", "EH1"), ("i", "IH1"), ("o", "AA1"), ("u", "AH1"), ("y", "IY0"),
        ("b", "B"), ("c", "K"), ("d", "D"), ("f", "F"), ("g", "G"), ("h", "HH"), ("j", "JH"),
        ("k", "K"), ("l", "L"), ("m", "M"), ("n", "N"), ("p", "P"), ("r", "R"), ("s", "S"),
        ("t", "T"), ("v", "V"), ("w", "W"), ("x", "K S"), ("z", "Z"),
    )
)
_LONG_VOWEL = {"AE1": "EY1", "EH1": "IY1", "IH1": "AY1", "AA1": "OW1", "AH1": "UW1"}


def _parse_lexicon(text: str) -> dict[str, tuple[str, ...]]:
    lex: dict[str, tuple[str, ...]] = {}
    for entry in text.replace("\n", "|").split("|"):
        if entry.strip():
            word, *phones = entry.split()
            lex.setdefault(word, tuple(phones))
    return lex


FUNCTION_WORDS: tuple[str, ...] = tuple(_parse_lexicon(_FUNCTION_TEXT))
CONTENT_WORDS: tuple[str, ...] = tuple(w for w in _parse_lexicon(_CONTENT_TEXT) if w not in FUNCTION_WORDS)
LEXICON: dict[str, tuple[str, ...]] = {**_parse_lexicon(_CONTENT_TEXT), **_parse_lexicon(_FUNCTION_TEXT)}


def letters_to_phonemes(word: str) -> tuple[str, ...]:
    """Rule-based pronunciation of a lower-case word (first vowel stressed, others reduced)."""
    w = "".join(ch for ch in word.lower() if ch.isalpha())
    silent_e = len(w) > 3 and w.endswith("e") and w[-2] not in "aeiouy" and w[-3] in "aeiou"
    if silent_e:
        w = w[:-1]
    out: list[str] = []
    i = 0
    while i < len(w):
        for g, p in _LTS_RULES:
            if w.startswith(g, i):
                out.extend(p)
                i += len(g)
                break
        else:
            i += 1
    vowels = [k for k, p in enumerate(out) if p[-1].isdigit()]
    if silent_e and vowels:
        out[vowels[-1]] = _LONG_VOWEL.get(out[vowels[-1]], out[vowels[-1]])
    for n, k in enumerate(vowels):  # one primary stress, on the first vowel
        if n > 0 and out[k].endswith("1"):
            out[k] = "AH0" if out[k] in ("AE1", "AH1", "AA1", "EH1") else out[k][:-1] + "0"
    return tuple(out)


def word_to_phonemes(word: str) -> tuple[str, ...]:
    """Lexicon pronunciation, else letter-to-sound rules."""
    return LEXICON.get(word.lower()) or letters_to_phonemes(word)


def random_sentence(rng: np.random.Generator, n_words: int | None = None) -> list[str]:
    """A random word sequence, function and content words interleaved roughly as in English."""
    n = int(n_words or rng.integers(3, 13))
    words = []
    for _ in range(n):
        pool = FUNCTION_WORDS if rng.random() < 0.45 else CONTENT_WORDS
        words.append(pool[int(rng.integers(len(pool)))])
    return words


# ----------------------------------------------------------------------------------------------
# 2. Phonemes with durations
# ----------------------------------------------------------------------------------------------

# Inherent durations in ms (Klatt 1979), stressed, before scaling to connected speech.
_KLATT_MS: dict[str, float] = {
    "AA": 240, "AE": 230, "AH": 140, "AO": 240, "AW": 260, "AY": 250, "EH": 150, "ER": 180, "EY": 190,
    "IH": 135, "IY": 155, "OW": 220, "OY": 280, "UH": 160, "UW": 210,
    "B": 85, "CH": 70, "D": 75, "DH": 50, "F": 100, "G": 80, "HH": 80, "JH": 70, "K": 80, "L": 80,
    "M": 70, "N": 60, "NG": 95, "P": 90, "R": 80, "S": 105, "SH": 105, "T": 75, "TH": 90, "V": 60,
    "W": 80, "Y": 80, "Z": 75, "ZH": 70,
}
CONNECTED_SCALE = 0.58   # connected speech runs at about 0.55-0.65 of the inherent durations
UNSTRESSED_SCALE = 0.6
PHRASE_FINAL_SCALE = 1.5
MIN_BILABIAL_S = 0.06    # a bilabial closure lasts at least two frames at 30 fps


@dataclass(frozen=True)
class Phone:
    """One segment: ARPAbet symbol without stress ("sil" for pauses), start and duration in s."""

    symbol: str
    start: float
    duration: float
    stress: int = 0
    emphasis: float = 1.0    # per-word jaw emphasis

    @property
    def centre(self) -> float:
        return self.start + 0.5 * self.duration


def _sentence_phones(rng: np.random.Generator, words: list[str], t: float, rate: float) -> tuple[list[Phone], float]:
    phones: list[Phone] = []
    phrase_break = int(rng.integers(3, 8))
    for k, word in enumerate(words):
        pron = word_to_phonemes(word)
        emphasis = float(np.exp(rng.normal(0.0, 0.2)))
        final = k == len(words) - 1 or (k + 1) % phrase_break == 0
        last_vowel = max((i for i, p in enumerate(pron) if p[-1].isdigit()), default=-1)
        for i, p in enumerate(pron):
            sym, stress = (p[:-1], int(p[-1])) if p[-1].isdigit() else (p, 0)
            d = _KLATT_MS[sym] * 1e-3 * CONNECTED_SCALE / rate * float(np.exp(rng.normal(0.0, 0.18)))
            if p[-1].isdigit() and stress == 0:
                d *= UNSTRESSED_SCALE
            if final and i >= last_vowel >= 0:
                d *= PHRASE_FINAL_SCALE
            if sym in ("M", "B", "P"):
                d = max(d, MIN_BILABIAL_S)
            phones.append(Phone(sym, t, d, stress, emphasis))
            t += d
        if final and k < len(words) - 1:  # a phrase break inside the sentence
            d = float(rng.uniform(0.12, 0.4))
            phones.append(Phone("sil", t, d))
            t += d
    return phones, t


def plan_phones(rng: np.random.Generator, seconds: float, rate: float = 1.0) -> tuple[list[Phone], list[list[str]]]:
    """Phones covering [0, seconds): random sentences separated by pauses, silence at both ends."""
    t = float(rng.uniform(0.2, 0.8))
    phones = [Phone("sil", 0.0, t)]
    sentences = []
    while t < seconds:
        words = random_sentence(rng)
        sentences.append(words)
        new, t = _sentence_phones(rng, words, t, rate)
        phones.extend(new)
        d = float(rng.uniform(0.3, 1.2))
        phones.append(Phone("sil", t, d))
        t += d
    return phones, sentences


# ----------------------------------------------------------------------------------------------
# 3. Viseme targets and dominance
# ----------------------------------------------------------------------------------------------

# Articulatory groups: each has its own dominance per segment. "closure" is not a channel but the
# closure strength kappa that `close_lips` turns into closing weights on the rig.
GROUPS: dict[str, tuple[str, ...]] = {
    "jaw": ("jawOpen", "jawForward"),
    "round": ("mouthFunnel", "mouthPucker"),
    "spread": ("mouthStretchLeft", "mouthStretchRight", "mouthSmileLeft", "mouthSmileRight",
               "mouthDimpleLeft", "mouthDimpleRight"),
    "lower": ("mouthLowerDownLeft", "mouthLowerDownRight", "mouthRollLower", "mouthShrugLower"),
    "upper": ("mouthUpperUpLeft", "mouthUpperUpRight", "mouthRollUpper", "mouthShrugUpper"),
    "press": ("mouthPressLeft", "mouthPressRight"),
    "closure": ("kappa",),
}
# Short keys used in the viseme table; sided keys fill both sides.
_KEYS: dict[str, tuple[str, ...]] = {
    "J": ("jawOpen",), "JF": ("jawForward",), "F": ("mouthFunnel",), "P": ("mouthPucker",),
    "S": ("mouthStretchLeft", "mouthStretchRight"), "M": ("mouthSmileLeft", "mouthSmileRight"),
    "D": ("mouthDimpleLeft", "mouthDimpleRight"),
    "LD": ("mouthLowerDownLeft", "mouthLowerDownRight"), "RL": ("mouthRollLower",), "SL": ("mouthShrugLower",),
    "UU": ("mouthUpperUpLeft", "mouthUpperUpRight"), "RU": ("mouthRollUpper",), "SU": ("mouthShrugUpper",),
    "PR": ("mouthPressLeft", "mouthPressRight"), "C": ("kappa",),
}
# Viseme targets (ARKit weights at a nominal style; kappa is the closure strength). Diphthongs have
# two targets, each over half the segment. The mixes follow what real ARKit captures use (measured
# on the train takes, binned by inner-lip gap): openings of 1-2 cm come with mouthLowerDown ~0.3,
# stretch ~0.2 and mouthClose ~0.4 x jawOpen; closed lips with jawOpen ~0, mouthShrugLower ~0.3,
# mouthRollLower ~0.2, mouthShrugUpper ~0.2 and little mouthPress or mouthClose.
_VISEME_TEXT = {
    "AA": "J .38 LD .45 UU .08 S .15", "AE": "J .3 LD .39 UU .18 S .28", "AH": "J .25 LD .33 UU .08 S .1",
    "AO": "J .32 LD .26 F .3 P .05", "AW": "J .34 LD .39 S .1 / J .12 P .35 F .25 LD .07",
    "AY": "J .34 LD .39 S .12 / J .1 LD .16 S .3 M .08", "EH": "J .2 LD .33 UU .1 S .2",
    "ER": "J .12 LD .13 F .3 P .15", "EY": "J .18 LD .29 S .2 / J .1 LD .16 S .3 M .08",
    "IH": "J .12 LD .20 UU .05 S .25", "IY": "J .08 LD .13 UU .05 S .32 M .1",
    "OW": "J .26 LD .20 F .35 P .08 / J .14 LD .07 F .3 P .35", "OY": "J .28 LD .20 F .35 P .1 / J .1 LD .16 S .28",
    "UH": "J .13 LD .13 F .25 P .15", "UW": "J .09 LD .05 P .45 F .25",
    "P": "J .01 C 1 PR .12 RL .22 SL .12 SU .15", "B": "J .01 C 1 PR .08 RL .2 SL .1 SU .15",
    "M": "J .01 C 1 PR .06 RL .2 SL .1 SU .12",
    "F": "J .05 RL .45 UU .18 SL .15 SU .1 C .35", "V": "J .05 RL .4 UU .15 SL .15 SU .1 C .3",
    "TH": "J .1 LD .15", "DH": "J .09 LD .12", "T": "J .08 LD .1", "D": "J .08 LD .1", "N": "J .07 LD .08",
    "L": "J .12 LD .12", "S": "J .04 LD .1 UU .05 S .22", "Z": "J .04 LD .1 UU .05 S .18",
    "SH": "J .07 LD .12 UU .12 F .4 P .12", "ZH": "J .07 LD .12 UU .12 F .35 P .12",
    "CH": "J .07 LD .12 UU .12 F .4 P .15", "JH": "J .07 LD .12 UU .12 F .35 P .12",
    "K": "J .12 LD .1", "G": "J .12 LD .1", "NG": "J .11 LD .08", "HH": "J .15 LD .12",
    "R": "J .1 LD .05 P .2 F .25", "W": "J .06 P .5 F .3", "Y": "J .07 LD .08 S .28 M .08",
    "sil": "J .02 C .5",
}
# Dominance alpha per group by phoneme class; unnamed groups get "rest".
_DOMINANCE: dict[str, dict[str, float]] = {
    "vowel": {"jaw": 1.0, "round": 0.8, "spread": 0.8, "lower": 0.8, "upper": 0.8, "press": 0.3, "closure": 1.0},
    "bilabial": {"jaw": 4.0, "round": 0.15, "spread": 0.2, "lower": 2.0, "upper": 1.0, "press": 5.0, "closure": 10.0},
    "labiodental": {"jaw": 0.6, "round": 0.15, "spread": 0.2, "lower": 5.0, "upper": 2.0, "press": 0.5, "closure": 3.0},
    "dental": {"jaw": 0.8, "round": 0.15, "spread": 0.2, "lower": 0.5, "upper": 0.2, "press": 0.3, "closure": 0.5},
    "alveolar": {"jaw": 0.8, "round": 0.1, "spread": 0.15, "lower": 0.1, "upper": 0.1, "press": 0.1, "closure": 0.3},
    "sibilant": {"jaw": 1.2, "round": 0.15, "spread": 0.6, "lower": 0.2, "upper": 0.2, "press": 0.2, "closure": 0.6},
    "postalveolar": {"jaw": 0.8, "round": 1.5, "spread": 0.5, "lower": 0.4, "upper": 0.6, "press": 0.3, "closure": 0.6},
    "velar": {"jaw": 0.4, "round": 0.1, "spread": 0.1, "lower": 0.1, "upper": 0.1, "press": 0.1, "closure": 0.3},
    "glottal": {"jaw": 0.05, "round": 0.03, "spread": 0.03, "lower": 0.03, "upper": 0.03, "press": 0.03, "closure": 0.1},
    "approximant": {"jaw": 0.5, "round": 2.0, "spread": 0.6, "lower": 0.3, "upper": 0.3, "press": 0.2, "closure": 0.4},
    "pause": {"jaw": 0.3, "round": 0.3, "spread": 0.3, "lower": 0.3, "upper": 0.3, "press": 0.3, "closure": 0.4},
}
_CLASS: dict[str, str] = {
    **{v: "vowel" for v in ("AA", "AE", "AH", "AO", "AW", "AY", "EH", "ER", "EY", "IH", "IY", "OW", "OY", "UH", "UW")},
    "P": "bilabial", "B": "bilabial", "M": "bilabial", "F": "labiodental", "V": "labiodental",
    "TH": "dental", "DH": "dental", "T": "alveolar", "D": "alveolar", "N": "alveolar", "L": "alveolar",
    "S": "sibilant", "Z": "sibilant", "SH": "postalveolar", "ZH": "postalveolar", "CH": "postalveolar",
    "JH": "postalveolar", "K": "velar", "G": "velar", "NG": "velar", "HH": "glottal",
    "R": "approximant", "W": "approximant", "Y": "approximant", "sil": "pause",
}
BILABIALS = ("P", "B", "M")
# Time constants (s) of the dominance decay per group: closure is sharp, rounding spreads far.
_WIDTH_S = {"jaw": 0.07, "round": 0.10, "spread": 0.09, "lower": 0.06, "upper": 0.06, "press": 0.05, "closure": 0.04}
_PLATEAU = {"vowel": 0.35, "pause": 0.4, "bilabial": 0.45}
_REST_DOMINANCE = 1e-3

# Columns of the internal (T, 53) array: the 52 channels, then kappa.
_COLS: dict[str, int] = {**CHANNEL_INDEX, "kappa": len(CHANNELS)}


def _parse_targets(text: str) -> list[np.ndarray]:
    targets = []
    for part in text.split("/"):
        vec = np.zeros(len(_COLS))
        toks = part.split()
        for key, val in zip(toks[::2], toks[1::2]):
            for name in _KEYS[key]:
                vec[_COLS[name]] = float(val)
        targets.append(vec)
    return targets


VISEMES: dict[str, list[np.ndarray]] = {p: _parse_targets(t) for p, t in _VISEME_TEXT.items()}


# ----------------------------------------------------------------------------------------------
# 4. Coarticulation
# ----------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Style:
    """Per-take speaking style (drawn by `draw_style`)."""

    rate: float = 1.0            # speaking rate (durations divide by it)
    jaw_gain: float = 1.0
    lip_gain: float = 1.0        # rounding, spreading and lip raise/lower
    asymmetry: float = 0.0       # left gain 1+a, right gain 1-a on sided mouth channels
    smile_bias: float = 0.0      # mean added mouthSmile, slowly varying
    precision: float = 1.0       # >1 = crisper (narrower dominance), <1 = more coarticulation
    closed_gap_cm: float = 0.05  # inner-lip gap at a full closure
    pause_closure: float = 0.5   # how closed the lips are in pauses (kappa target)


def draw_style(rng: np.random.Generator) -> Style:
    return Style(
        rate=float(np.exp(rng.uniform(np.log(0.8), np.log(1.25)))),
        jaw_gain=float(np.exp(rng.uniform(np.log(0.7), np.log(1.7)))),
        lip_gain=float(np.exp(rng.uniform(np.log(0.6), np.log(1.4)))),
        asymmetry=float(rng.uniform(-0.15, 0.15)),
        smile_bias=float(rng.uniform(0.0, 0.35) if rng.random() < 0.6 else rng.uniform(0.0, 0.05)),
        precision=float(rng.uniform(0.75, 1.3)),
        closed_gap_cm=float(rng.uniform(0.02, 0.12)),
        pause_closure=float(rng.uniform(0.2, 1.0)),
    )


def _segments(phones: list[Phone], style: Style) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, list[str]]:
    """Flatten phones into segments (diphthongs split): centres, half-plateaus, targets, alphas."""
    centres, plateaus, targets, alphas, classes = [], [], [], [], []
    for ph in phones:
        cls = _CLASS[ph.symbol]
        parts = VISEMES[ph.symbol]
        d = ph.duration / len(parts)
        for k, tgt in enumerate(parts):
            tgt = tgt.copy()
            tgt[_COLS["jawOpen"]] *= ph.emphasis if cls == "vowel" else 1.0
            if ph.symbol == "sil":
                tgt[_COLS["kappa"]] = style.pause_closure
            stress = 1.0 if cls != "vowel" else (1.15 if ph.stress == 1 else 0.8 if ph.stress == 0 else 1.0)
            centres.append(ph.start + (k + 0.5) * d)
            plateaus.append(_PLATEAU.get(cls, 0.25) * d)
            targets.append(tgt)
            alphas.append([_DOMINANCE[cls][g] * stress for g in GROUPS])
            classes.append(cls)
    return np.asarray(centres), np.asarray(plateaus), np.asarray(targets), np.asarray(alphas), classes


def coarticulate(phones: list[Phone], n_frames: int, fps: float, style: Style) -> np.ndarray:
    """Dominance-blended curves: (T, 53) = the 52 channels (only speech channels set) and kappa."""
    centres, plateaus, targets, alphas, _ = _segments(phones, style)
    t = np.arange(n_frames) / fps
    out = np.zeros((n_frames, len(_COLS)))
    for g, (group, names) in enumerate(GROUPS.items()):
        width = _WIDTH_S[group] / style.precision
        # (S, T) dominance of every segment at every frame
        dist = np.maximum(0.0, np.abs(t[None, :] - centres[:, None]) - plateaus[:, None])
        dom = alphas[:, g : g + 1] * np.exp(-dist / width)
        cols = [_COLS[n] for n in names]
        out[:, cols] = (dom.T @ targets[:, cols]) / (dom.sum(0)[:, None] + _REST_DOMINANCE)
    return out


# ----------------------------------------------------------------------------------------------
# 5. Lip closure solved on the rig
# ----------------------------------------------------------------------------------------------


def _lip_gap_model(rig: Rig) -> tuple[np.ndarray, np.ndarray]:
    """Inner-lip vector (landmark 62 minus 66) at neutral (3,) and per channel (51, 3), in cm."""
    a, b = rig._row(62), rig._row(66)
    return rig.neutral[a] - rig.neutral[b], rig.deltas[a] - rig.deltas[b]


def closure_strength(blended: np.ndarray, lo: float = 0.05, hi: float = 0.85) -> np.ndarray:
    """Blended closure target -> kappa: a smoothstep, so that a bilabial's plateau (where its
    dominance wins, blended > hi) closes fully and the vowels' low values open fully."""
    x = np.clip((np.asarray(blended) - lo) / (hi - lo), 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def suppress_openers(weights: np.ndarray, kappa: np.ndarray) -> np.ndarray:
    """Where the lips close (kappa -> 1), funnel becomes pucker and lip raise/lower fade out.

    A rounded bilabial is a closed pucker, not an open funnel: mouthClose cannot cancel the gap
    that mouthFunnel, mouthLowerDown and mouthUpperUp open, so they give way to the closure.
    """
    w = np.array(weights, dtype=np.float64)
    k = np.clip(kappa, 0.0, 1.0) ** 2
    funnel = w[:, CHANNEL_INDEX["mouthFunnel"]].copy()
    w[:, CHANNEL_INDEX["mouthFunnel"]] = funnel * (1.0 - k)
    w[:, CHANNEL_INDEX["mouthPucker"]] = np.clip(w[:, CHANNEL_INDEX["mouthPucker"]] + 0.7 * k * funnel, 0.0, 1.0)
    for name in ("mouthLowerDownLeft", "mouthLowerDownRight", "mouthUpperUpLeft", "mouthUpperUpRight"):
        w[:, CHANNEL_INDEX[name]] *= 1.0 - k
    return w


# Channels that close the inner-lip gap, with ridge penalties that favour the real captures' mix
# (shrug and roll of the lower lip first, mouthClose where the jaw is open); the penalties were
# picked by `probe_transfer` of 2 x 240 s of procedural speech to the train takes (0.0069 ->
# 0.0065; val split 0.0020 -> 0.0018). Their (y, z) directions
# differ (mouthClose (-4.0, -1.7) cm, mouthShrugLower (-0.6, -0.4), mouthRollLower (-0.6, +0.6)),
# so together they cancel a gap that lip rolls, stretch or smile have tilted.
CLOSERS: dict[str, float] = {"mouthShrugLower": 0.3, "mouthRollLower": 0.1, "mouthClose": 0.8,
                             "mouthRollUpper": 0.5, "mouthPressLeft": 0.4, "mouthPressRight": 0.4}
# ARKit captures carry mouthClose with an open jaw (~0.3-0.4 x jawOpen), the tracker's own mix.
JAW_CLOSE_COUPLING = 0.3


def _nonneg_ridge(gram: np.ndarray, b: np.ndarray, free: np.ndarray | None = None) -> np.ndarray:
    """Batched min |A x - r|^2 + |L x|^2 over x >= 0, given gram = A'A + L'L and b = A'r (F, k).

    Active-set iterations: solve on the free variables, drop those that went negative, repeat.
    `free` (F, k) masks out variables that may not move at all (saturated channels).
    """
    k = gram.shape[0]
    free = np.ones(b.shape, dtype=bool) if free is None else free.copy()
    for _ in range(k):
        g = gram[None] * (free[:, :, None] & free[:, None, :]) + np.eye(k)[None] * ~free[:, :, None]
        x = np.linalg.solve(g, (b * free)[..., None])[..., 0]
        neg = (x < 0.0) & free
        if not neg.any():
            break
        free &= ~neg
    return np.maximum(x, 0.0)


def close_lips(weights: np.ndarray, kappa: np.ndarray, rig: Rig, closed_gap_cm: float = 0.05) -> np.ndarray:
    """Adds closing weights so that the inner-lip gap becomes (1-kappa)*gap + kappa*closed_gap_cm.

    The rig is linear in the weights, so the inner-lip vector is v + sum a_i D_i over the CLOSERS
    channels; per frame, a >= 0 is the ridge-penalised non-negative least-squares solution that
    shrinks v to the wanted length along itself. weights: (T, 52); kappa: (T,) in [0, 1].
    """
    w = np.array(weights, dtype=np.float64)
    v0, dv = _lip_gap_model(rig)
    cols = [CHANNEL_INDEX[c] for c in CLOSERS]
    a_mat = dv[cols].T                                     # (3, k)
    gap = np.linalg.norm(v0[None] + w[:, : dv.shape[0]] @ dv, axis=1)
    want = (1.0 - kappa) * gap + kappa * closed_gap_cm
    # Later passes close what the ridge and the [0, 1] clip left open; the last one lets mouthClose
    # (strong, but unlike the captures' closures) finish where the lower lip alone cannot.
    last = [0.05 if c == "mouthClose" else p for c, p in CLOSERS.items()]
    for penalties in (list(CLOSERS.values()), list(CLOSERS.values()), last):
        v = v0[None] + w[:, : dv.shape[0]] @ dv            # (T, 3)
        gap = np.linalg.norm(v, axis=1)
        todo = np.flatnonzero(gap > want + 1e-4)
        if todo.size == 0:
            break
        rhs = v[todo] * (want[todo] / gap[todo] - 1.0)[:, None]   # wanted change of the vector
        a = _nonneg_ridge(a_mat.T @ a_mat + np.diag(np.square(penalties)), rhs @ a_mat,
                          free=w[np.ix_(todo, cols)] < 1.0 - 1e-6)
        w[np.ix_(todo, cols)] = np.clip(w[np.ix_(todo, cols)] + a, 0.0, 1.0)
    return w


# ----------------------------------------------------------------------------------------------
# 6. Blinks
# ----------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class BlinkStats:
    """Blink timing and shape, fitted on real eyeBlink curves. Frames are at 30 fps.

    duration_frames is the full width at half height; closing_frames / opening_frames split it at
    the peak (closing is usually faster). Intervals are peak-to-peak, in seconds.
    """

    duration_frames: float = 5.0
    closing_frames: float = 2.0
    opening_frames: float = 3.0
    interval_mean_s: float = 3.5
    interval_std_s: float = 2.5
    peak_mean: float = 0.85
    peak_std: float = 0.1
    count: int = 0               # blinks the fit saw (0 = defaults)


_BLINK_FPS = 30.0


def _blink_signal(take: Take) -> tuple[np.ndarray, np.ndarray]:
    """Mean eyeBlink of both eyes and its slow baseline (lid level without the blinks)."""
    b = 0.5 * (np.asarray(take.weights[:, CHANNEL_INDEX["eyeBlinkLeft"]], dtype=np.float64)
               + np.asarray(take.weights[:, CHANNEL_INDEX["eyeBlinkRight"]], dtype=np.float64))
    size = max(3, int(round(1.5 * take.fps)))
    base = ndimage.percentile_filter(b, 20, size=size, mode="nearest")
    return b, ndimage.uniform_filter1d(base, size, mode="nearest")


def detect_blinks(take: Take, min_height: float = 0.2, max_width_s: float = 0.6) -> dict[str, np.ndarray]:
    """Blink peaks of a take: frame, full width at half height, left/right half-widths (take frames)."""
    b, base = _blink_signal(take)
    x = b - base
    peaks, _ = signal.find_peaks(x, height=min_height, prominence=0.15, distance=max(2, int(0.15 * take.fps)))
    if peaks.size == 0:
        return {k: np.zeros(0) for k in ("peak", "width", "closing", "opening", "height")}
    width, _, left, right = signal.peak_widths(x, peaks, rel_height=0.5)
    keep = width <= max_width_s * take.fps
    return {"peak": peaks[keep], "width": width[keep], "closing": (peaks - left)[keep],
            "opening": (right - peaks)[keep], "height": b[peaks][keep]}


def fit_blink_stats(real_takes: list[Take]) -> BlinkStats:
    """Blink duration, shape, interval and peak statistics over real takes (defaults if none found)."""
    widths, closing, opening, intervals, heights = [], [], [], [], []
    for take in real_takes:
        found = detect_blinks(take)
        scale = _BLINK_FPS / take.fps
        widths += list(found["width"] * scale)
        closing += list(found["closing"] * scale)
        opening += list(found["opening"] * scale)
        heights += list(found["height"])
        gaps = np.diff(found["peak"]) / take.fps
        intervals += list(gaps[gaps < 20.0])
    if len(widths) < 2:
        return BlinkStats()
    iv = np.asarray(intervals) if len(intervals) >= 2 else np.asarray([3.5, 6.0])
    return BlinkStats(
        duration_frames=float(np.median(widths)), closing_frames=float(np.median(closing)),
        opening_frames=float(np.median(opening)), interval_mean_s=float(iv.mean()),
        interval_std_s=float(iv.std()), peak_mean=float(np.mean(heights)),
        peak_std=float(np.std(heights)), count=len(widths),
    )


def blink_pulse(t: np.ndarray, t0: float, closing_s: float, opening_s: float) -> np.ndarray:
    """Asymmetric blink profile, 1 at t0, 1/2 at t0 - closing_s and t0 + opening_s."""
    half = np.where(t < t0, closing_s, opening_s)
    return np.exp(-np.log(2.0) * ((t - t0) / half) ** 2)


def synth_blinks(rng: np.random.Generator, n_frames: int, fps: float,
                 stats: BlinkStats) -> tuple[np.ndarray, np.ndarray, list[float]]:
    """Blinks drawn from the stats: pulse (T,) in [0, 1] (1 at each apex), the apex lid level of
    the blink under way (T,), and the apex times (s). Intervals are gamma-distributed."""
    k = (stats.interval_mean_s / max(stats.interval_std_s, 1e-3)) ** 2   # gamma shape
    theta = stats.interval_mean_s / k
    t = np.arange(n_frames) / fps
    pulse, peaks = np.zeros(n_frames), np.zeros(n_frames)
    times = []
    now = float(rng.uniform(0.0, stats.interval_mean_s))
    while now < n_frames / fps:
        scale = float(np.exp(rng.normal(0.0, 0.15)))
        p = blink_pulse(t, now, stats.closing_frames / _BLINK_FPS * scale, stats.opening_frames / _BLINK_FPS * scale)
        peak = float(np.clip(rng.normal(stats.peak_mean, stats.peak_std), 0.3, 1.0))
        mine = p > pulse
        pulse[mine], peaks[mine] = p[mine], peak
        times.append(now)
        now += max(0.3, float(rng.gamma(k, theta)))
    return pulse, peaks, times


# ----------------------------------------------------------------------------------------------
# 7. Upper face and head from real takes
# ----------------------------------------------------------------------------------------------

UPPER_FROM_REAL: tuple[str, ...] = tuple(
    c for c in CHANNELS if c.startswith(("brow", "eyeSquint", "eyeWide", "eyeLook"))
)
_REST_CHANNELS: tuple[str, ...] = tuple(
    c for c in CHANNELS if c.startswith(("jaw", "mouth", "cheek", "nose")) and c != "mouthClose"
)


def _resample(x: np.ndarray, fps_in: float, fps_out: float) -> np.ndarray:
    if abs(fps_in - fps_out) < 1e-6:
        return np.asarray(x, dtype=np.float64)
    t_out = np.arange(int(np.floor((x.shape[0] - 1) / fps_in * fps_out)) + 1) / fps_out
    t_in = np.arange(x.shape[0]) / fps_in
    return np.stack([np.interp(t_out, t_in, x[:, k]) for k in range(x.shape[1])], axis=1)


def _valid_start(rng: np.random.Generator, take: Take, n: int, seg: int, fps: float, tries: int = 20) -> int:
    """A random segment start, avoiding the take's tracking gaps (meta["valid"]) when it can."""
    valid = take.meta.get("valid")
    ok = None if valid is None or abs(take.fps - fps) > 1e-6 else np.asarray(valid, dtype=bool)
    start = int(rng.integers(0, n - seg + 1))
    for _ in range(tries if ok is not None and len(ok) == n else 0):
        if ok[start : start + seg].all():
            break
        start = int(rng.integers(0, n - seg + 1))
    return start


def real_segments(rng: np.random.Generator, real_takes: list[Take], n_frames: int, fps: float) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """(T, 52) weights and (T, 9) rotations spliced from random real segments (3-12 s), crossfaded."""
    w_out, r_out = np.zeros((n_frames, len(CHANNELS))), np.zeros((n_frames, len(ROTATIONS)))
    if not real_takes:
        return w_out, r_out, []
    lengths = np.asarray([t.seconds for t in real_takes])
    fade = int(round(0.3 * fps))
    filled, used = 0, []
    while filled < n_frames:
        take = real_takes[int(rng.choice(len(real_takes), p=lengths / lengths.sum()))]
        w = _resample(np.asarray(take.weights), take.fps, fps)
        r = _resample(np.asarray(take.rotations), take.fps, fps) if take.rotations is not None else np.zeros((w.shape[0], 9))
        seg = min(w.shape[0], int(rng.uniform(3.0, 12.0) * fps), n_frames - filled + fade)
        start = _valid_start(rng, take, w.shape[0], seg, fps)
        used.append(f"{take.id}@{start / fps:.1f}s+{seg / fps:.1f}s")
        ws, rs = w[start : start + seg], r[start : start + seg]
        overlap = min(fade, filled, seg)
        if overlap:
            ramp = np.linspace(0.0, 1.0, overlap + 2)[1:-1, None]
            a = filled - overlap
            w_out[a:filled] = (1 - ramp) * w_out[a:filled] + ramp * ws[:overlap]
            r_out[a:filled] = (1 - ramp) * r_out[a:filled] + ramp * rs[:overlap]
        n = min(seg - overlap, n_frames - filled)
        w_out[filled : filled + n], r_out[filled : filled + n] = ws[overlap : overlap + n], rs[overlap : overlap + n]
        filled += n
    return w_out, r_out, used


def _rest_pose(rng: np.random.Generator, real_takes: list[Take]) -> np.ndarray:
    """(52,) a resting lower-face pose: a random real take's 20th percentile, scaled by 0.6-1.1."""
    rest = np.zeros(len(CHANNELS))
    if real_takes:
        take = real_takes[int(rng.integers(len(real_takes)))]
        cols = [CHANNEL_INDEX[c] for c in _REST_CHANNELS]
        rest[cols] = np.quantile(np.asarray(take.weights)[:, cols], 0.2, axis=0) * rng.uniform(0.6, 1.1)
    rest[CHANNEL_INDEX["jawOpen"]] = min(rest[CHANNEL_INDEX["jawOpen"]], 0.03)  # captures rest near 0
    return rest


def _smooth_curve(rng: np.random.Generator, n: int, fps: float, period_s: float) -> np.ndarray:
    """Smooth noise in about [-1, 1], varying over `period_s`."""
    knots = max(2, int(n / (period_s * fps)) + 2)
    return np.interp(np.linspace(0, knots - 1, n), np.arange(knots), rng.uniform(-1.0, 1.0, knots))


# ----------------------------------------------------------------------------------------------
# 8. Assembly
# ----------------------------------------------------------------------------------------------

_SIDED = np.asarray([c != mirror_name(c) and c.startswith(("mouth", "jaw")) for c in CHANNELS])
_LEFT = np.asarray([c.endswith("Left") for c in CHANNELS])
_LIP_COLS = [CHANNEL_INDEX[n] for g in ("round", "spread", "lower", "upper", "press") for n in GROUPS[g]]


# Lower-face expression channels that follow the real segment's slow expression (emotional speech).
EXPRESSION: tuple[str, ...] = ("mouthSmileLeft", "mouthSmileRight", "mouthFrownLeft", "mouthFrownRight",
                               "mouthDimpleLeft", "mouthDimpleRight", "cheekSquintLeft", "cheekSquintRight",
                               "noseSneerLeft", "noseSneerRight")
_EXPR_COLS = [CHANNEL_INDEX[c] for c in EXPRESSION]
_LOWER = np.asarray([c in _REST_CHANNELS for c in CHANNELS])


def speech_curves(rng: np.random.Generator, style: Style, n: int, fps: float) -> tuple[np.ndarray, np.ndarray, list[Phone], list[list[str]]]:
    """Styled speech weights (T, 52) (speech channels only, no rest pose), kappa (T,), phones, text."""
    phones, sentences = plan_phones(rng, n / fps, style.rate)
    art = coarticulate(phones, n, fps, style)
    kappa = closure_strength(art[:, -1])
    speech = art[:, : len(CHANNELS)]
    speech[:, CHANNEL_INDEX["jawOpen"]] *= style.jaw_gain
    speech[:, _LIP_COLS] *= style.lip_gain
    sided_gain = np.where(_SIDED, np.where(_LEFT, 1.0 + style.asymmetry, 1.0 - style.asymmetry), 1.0)
    speech *= sided_gain[None, :]
    smile = style.smile_bias * (1.0 + 0.5 * _smooth_curve(rng, n, fps, 4.0))
    for side in ("Left", "Right"):
        speech[:, CHANNEL_INDEX[f"mouthSmile{side}"]] += smile * sided_gain[CHANNEL_INDEX[f"mouthSmile{side}"]]
        speech[:, CHANNEL_INDEX[f"cheekSquint{side}"]] += 0.5 * smile
    # Capture-like jitter: small, smooth over ~2 frames.
    speech += ndimage.gaussian_filter1d(rng.normal(0.0, 0.01, speech.shape), 1.0, axis=0)
    return speech, kappa, phones, sentences


def _segment_expression(rng: np.random.Generator, segment: np.ndarray, fps: float) -> np.ndarray:
    """(T, 52) the real segment's expression channels, slowed (> ~1 s) and scaled 0.2-0.8 (or 0)."""
    out = np.zeros_like(segment)
    if rng.random() < 0.7:
        slow = ndimage.gaussian_filter1d(segment[:, _EXPR_COLS], 0.4 * fps, axis=0, mode="nearest")
        out[:, _EXPR_COLS] = slow * rng.uniform(0.2, 0.8)
    return out


# What the ARKit tracker does to the other eye channels during a blink, measured on the train takes
# (199 blinks, against the level 0.5 s either side): gaze reads as looking down (+0.31 per unit of
# blink above the lid baseline), eyeLookUp and eyeWide vanish, in/out lose about half, squint ~15%.
BLINK_LOOK_DOWN = 0.31
BLINK_SUPPRESS: dict[str, float] = {"eyeLookUp": 1.0, "eyeWide": 1.0, "eyeLookIn": 0.5, "eyeLookOut": 0.5,
                                    "eyeSquint": 0.15}
_BLINK_FULL = 0.6     # blink amount above baseline at which the suppression is complete (the mean)
_BLINK_ARTEFACT_COLS = [CHANNEL_INDEX[c] for c in CHANNELS if c.startswith(("eyeLook", "eyeWide", "eyeSquint"))]


def remove_blinks(weights: np.ndarray, fps: float) -> np.ndarray:
    """A real segment without its own blinks: eyeBlink set to the slow lid baseline, and the gaze,
    wide and squint channels (which the tracker disturbs during a blink) bridged linearly across
    each detected blink. (T, 52) -> (T, 52)."""
    w = np.array(weights, dtype=np.float64)
    seg = Take("segment", PROCEDURAL, fps, w)
    found = detect_blinks(seg)
    mask = np.zeros(len(w), dtype=bool)
    for p, c, o in zip(found["peak"], found["closing"], found["opening"]):
        mask[max(0, int(p - 2 * c) - 1) : int(p + 2 * o) + 2] = True
    if mask.any() and not mask.all():
        idx = np.arange(len(w))
        for col in _BLINK_ARTEFACT_COLS:
            w[mask, col] = np.interp(idx[mask], idx[~mask], w[~mask, col])
    base = _blink_signal(seg)[1]
    w[:, CHANNEL_INDEX["eyeBlinkLeft"]] = w[:, CHANNEL_INDEX["eyeBlinkRight"]] = base
    return w


def _with_blinks(rng: np.random.Generator, weights: np.ndarray, fps: float, stats: BlinkStats,
                 from_real: bool) -> tuple[np.ndarray, list[float]]:
    """Blinks drawn from the stats on top of the lid baseline, with the tracker's coupling to the
    gaze, wide and squint channels (`BLINK_LOOK_DOWN`, `BLINK_SUPPRESS`)."""
    n = weights.shape[0]
    if from_real:
        weights = remove_blinks(weights, fps)
    else:
        weights[:, CHANNEL_INDEX["eyeBlinkLeft"]] = weights[:, CHANNEL_INDEX["eyeBlinkRight"]] = 0.05
    pulse, peaks, times = synth_blinks(rng, n, fps, stats)
    for side in ("Left", "Right"):
        col = CHANNEL_INDEX[f"eyeBlink{side}"]
        base = weights[:, col].copy()
        amp = float(np.clip(rng.normal(1.0, 0.04), 0.9, 1.0))  # the two lids differ a little
        added = np.maximum(peaks * amp - base, 0.0) * pulse
        weights[:, col] = np.clip(base + added, 0.0, 1.0)
        suppress = np.clip(added / _BLINK_FULL, 0.0, 1.0)
        down = CHANNEL_INDEX[f"eyeLookDown{side}"]
        weights[:, down] = np.clip(weights[:, down] + BLINK_LOOK_DOWN * added, 0.0, 1.0)
        for prefix, share in BLINK_SUPPRESS.items():
            weights[:, CHANNEL_INDEX[f"{prefix}{side}"]] *= 1.0 - share * suppress
    return weights, times


def generate_take(seed_seq: np.random.SeedSequence, seconds: float, real_takes: list[Take], rig: Rig,
                  blinks: BlinkStats, fps: float = 30.0, index: int = 0) -> Take:
    """One procedural speech take of `seconds` (see the module docstring for the steps)."""
    rng = np.random.default_rng(seed_seq)
    style = draw_style(rng)
    n = int(round(seconds * fps))
    speech, kappa, phones, sentences = speech_curves(rng, style, n, fps)
    weights, rotations, used = real_segments(rng, real_takes, n, fps)
    rest = _rest_pose(rng, real_takes)
    rest[_EXPR_COLS] *= 0.5
    lower = rest + speech + _segment_expression(rng, weights, fps)
    weights[:, _LOWER] = np.clip(lower[:, _LOWER], 0.0, 1.0)
    weights[:, CHANNEL_INDEX["mouthClose"]] = JAW_CLOSE_COUPLING * weights[:, CHANNEL_INDEX["jawOpen"]]
    weights[:, CHANNEL_INDEX["tongueOut"]] = 0.0
    weights = close_lips(suppress_openers(weights, kappa), kappa, rig, style.closed_gap_cm)
    weights, blink_times = _with_blinks(rng, weights, fps, blinks, bool(real_takes))
    meta = {"style": style.__dict__, "sentences": [" ".join(s) for s in sentences], "phones": len(phones),
            "bilabial_times": [p.centre for p in phones if p.symbol in BILABIALS and p.centre < (n - 1) / fps],
            "blink_times": blink_times, "upper_face_from": used}
    return Take(id=f"procedural/{index:04d}", kind=PROCEDURAL, fps=fps, weights=weights.astype(np.float32),
                rotations=rotations.astype(np.float32), source=GENERATOR, license="generated (project)", meta=meta)


def with_real_upper_face(take: Take, real_takes: list[Take], seed: int) -> Take:
    """A copy of a mouth-only take (e.g. FACEGOOD) with brows, squint/wide, gaze and head rotation
    from random real (TRAIN) segments and blinks fitted on them, as the procedural takes get.

    The lower face is kept as it is; kind and id are kept, meta records the fill.
    """
    rng = np.random.default_rng(np.random.SeedSequence([seed, *map(ord, take.id)]))
    upper, rotations, used = real_segments(rng, real_takes, take.frames, take.fps)
    weights = np.array(take.weights, dtype=np.float64)
    cols = [CHANNEL_INDEX[c] for c in UPPER_FROM_REAL]
    weights[:, cols] = upper[:, cols]
    for side in ("Left", "Right"):  # the lid baseline comes from the real segment
        weights[:, CHANNEL_INDEX[f"eyeBlink{side}"]] = upper[:, CHANNEL_INDEX[f"eyeBlink{side}"]]
    weights, blink_times = _with_blinks(rng, weights, take.fps, fit_blink_stats(real_takes), bool(real_takes))
    meta = dict(take.meta, upper_face_from=used, blink_times=blink_times, upper_face="real segments + fitted blinks")
    return replace(take, weights=weights.astype(np.float32), rotations=rotations.astype(np.float32), meta=meta)


def take_lengths(rng: np.random.Generator, seconds: float) -> list[float]:
    """Take durations in [MIN_TAKE_S, MAX_TAKE_S] summing to `seconds` (one shorter take if
    `seconds` itself is below MIN_TAKE_S)."""
    lengths, left = [], float(seconds)
    while left > 1e-9:
        d = float(rng.uniform(MIN_TAKE_S, MAX_TAKE_S))
        if left <= MAX_TAKE_S and left < d + MIN_TAKE_S:
            d = left                      # the last take takes the rest
        elif left - d < MIN_TAKE_S:
            d = left - MIN_TAKE_S         # leave enough for a full last take
        lengths.append(d)
        left -= d
    return lengths


def generate_corpus(seconds: float, seed: int, real_takes: list[Take], rig: Rig, fps: float = 30.0) -> list[Take]:
    """Procedural speech takes of 10-40 s each totalling about `seconds`, deterministic for a seed.

    real_takes must be TRAIN takes only: upper face, head rotation, rest poses and the blink
    statistics come from them.
    """
    root = np.random.SeedSequence(seed)
    rng = np.random.default_rng(root.spawn(1)[0])
    lengths = take_lengths(rng, seconds)
    blinks = fit_blink_stats(real_takes)
    children = root.spawn(len(lengths) + 1)[1:]
    return [generate_take(children[k], d, real_takes, rig, blinks, fps, k) for k, d in enumerate(lengths)]


# ----------------------------------------------------------------------------------------------
# 9. Statistics for reports
# ----------------------------------------------------------------------------------------------

CLOSURE_THRESHOLDS_CM = (0.15, 0.25)


def _events_below(x: np.ndarray, thr: float) -> int:
    below = x < thr
    return int(np.sum(below[1:] & ~below[:-1]) + (1 if below.size and below[0] else 0))


def _hf_share(x: np.ndarray, fps: float, cutoff_hz: float = 3.0) -> float:
    x = x - x.mean()
    p = np.abs(np.fft.rfft(x)) ** 2
    f = np.fft.rfftfreq(x.size, 1.0 / fps)
    return float(p[f > cutoff_hz].sum() / max(p[1:].sum(), 1e-12))


def describe(takes: list[Take], rig: Rig) -> dict[str, dict]:
    """Per kind: seconds, closure rate per second (inner-lip gap below 0.15 / 0.25 cm), opening
    distribution (quantiles of lips_inner_vertical), opening peaks per second (syllable-like),
    share of inner-lip energy above 3 Hz, blink rate and median blink width (30-fps frames), and
    medians and IQRs of the six mouth controls (cm)."""
    by_kind: dict[str, list[Take]] = {}
    for t in takes:
        by_kind.setdefault(t.kind, []).append(t)
    out = {}
    for kind, group in by_kind.items():
        ctrls = [rig.controls(np.asarray(t.weights)) for t in group]
        liv = np.concatenate([c[:, 0] for c in ctrls])
        secs = float(sum(t.seconds for t in group))
        stats = {"takes": len(group), "seconds": round(secs, 1)}
        for thr in CLOSURE_THRESHOLDS_CM:
            stats[f"closures_per_s@{thr}"] = round(sum(_events_below(c[:, 0], thr) for c in ctrls) / secs, 3)
        stats["opening_quantiles_cm"] = {q: round(float(np.quantile(liv, q)), 3) for q in (0.05, 0.25, 0.5, 0.75, 0.95, 0.99)}
        peaks = sum(signal.find_peaks(c[:, 0], prominence=0.3)[0].size for c in ctrls)
        stats["opening_peaks_per_s"] = round(peaks / secs, 3)
        stats["hf_share_above_3hz"] = round(float(np.mean([_hf_share(c[:, 0], t.fps) for c, t in zip(ctrls, group)])), 4)
        found = [detect_blinks(t) for t in group]
        stats["blinks_per_s"] = round(sum(f["peak"].size for f in found) / secs, 3)
        widths = np.concatenate([f["width"] * _BLINK_FPS / t.fps for f, t in zip(found, group)])
        stats["blink_fwhm_frames30"] = round(float(np.median(widths)), 2) if widths.size else None
        allc = np.concatenate(ctrls)
        stats["median_cm"] = {name: round(float(np.median(allc[:, k])), 3) for k, name in enumerate(CONTROLS[:6])}
        stats["iqr_cm"] = {name: round(float(np.subtract(*np.quantile(allc[:, k], [0.75, 0.25]))), 3) for k, name in enumerate(CONTROLS[:6])}
        out[kind] = stats
    return out


_PROBE_OFFSETS = tuple(range(-8, 9, 2))   # control context of the transfer probe, frames
_LOWER_OUT = [CHANNEL_INDEX[c] for c in REGION_OUTPUTS["lower_face"]]


def _probe_features(ctrl: np.ndarray) -> np.ndarray:
    """(T, 6 * 9) the six mouth controls at frame offsets -8..8 step 2 (edge-clamped)."""
    idx = np.arange(len(ctrl))
    return np.concatenate([ctrl[np.clip(idx + o, 0, len(ctrl) - 1), :6] for o in _PROBE_OFFSETS], axis=1)


def probe_transfer(source: list, target: list, ridge: float = 1e-2) -> float:
    """Lower-face weight MSE on `target` of a ridge probe (mouth controls over +-8 frames ->
    lower-face weights) fitted on `source` alone: how far the generated material's controls ->
    weights relation is from real captures'. Items are (controls (T, 12), weights (T, 52)) pairs;
    `describe_transfer` takes Takes. The MSE is over all target frames together.
    """
    x = np.concatenate([_probe_features(c) for c, _ in source])
    y = np.concatenate([np.asarray(w)[:, _LOWER_OUT] for _, w in source])
    mu, sd, ym = x.mean(0), x.std(0) + 1e-6, y.mean(0)
    xn = (x - mu) / sd
    beta = np.linalg.solve(xn.T @ xn + ridge * len(xn) * np.eye(xn.shape[1]), xn.T @ (y - ym))
    tx = np.concatenate([_probe_features(c) for c, _ in target])
    ty = np.concatenate([np.asarray(w)[:, _LOWER_OUT] for _, w in target])
    return float(np.mean((np.clip(((tx - mu) / sd) @ beta + ym, 0.0, 1.0) - ty) ** 2))


def describe_transfer(takes: list[Take], real_takes: list[Take], rig: Rig) -> dict[str, float]:
    """Per kind of `takes`: `probe_transfer` from that kind alone to `real_takes` (e.g. the val
    split; lower = closer to real captures). Include real train takes in `takes` for scale."""
    def pairs(ts: list[Take]) -> list:
        return [(rig.controls(np.asarray(t.weights)), t.weights) for t in ts]

    target = pairs(real_takes)
    by_kind: dict[str, list[Take]] = {}
    for t in takes:
        by_kind.setdefault(t.kind, []).append(t)
    return {kind: round(probe_transfer(pairs(group), target), 5) for kind, group in by_kind.items()}


def format_description(desc: dict[str, dict]) -> str:
    """A Markdown table of `describe` output, one row per kind."""
    head = "| kind | takes | s | closures/s <0.15 | <0.25 | gap q05 | q50 | q95 | peaks/s | HF>3Hz | blinks/s |"
    rows = [head, "|" + "---|" * 11]
    for kind, s in desc.items():
        q = s["opening_quantiles_cm"]
        rows.append(f"| {kind} | {s['takes']} | {s['seconds']} | {s['closures_per_s@0.15']} | {s['closures_per_s@0.25']} "
                    f"| {q[0.05]} | {q[0.5]} | {q[0.95]} | {s['opening_peaks_per_s']} | {s['hf_share_above_3hz']} "
                    f"| {s['blinks_per_s']} |")
    return "\n".join(rows)


def report(data_root: str | None = None, seconds: float = 600.0, seed: int = 0) -> str:
    """The comparison table for the model card: real train speech-like takes, all real train
    takes, procedural speech and FACEGOOD, each its own row (`python -m facedit_models.speech`)."""
    from . import data, facegood  # facegood imports this module

    root = data.default_data_root() if data_root is None else data_root
    rig = Rig.load(f"{root}/rig")
    train = data.split_takes(data.load_real_takes(root), "train")
    speechy = [replace(t, kind="real (train utterances)") for t in train
               if t.id in ("alexdjulin/S07-001", "alexdjulin/S88-001", "alexdjulin/apfel")]
    takes = speechy + [replace(t, kind="real (all train)") for t in train]
    takes += generate_corpus(seconds, seed, train, rig) + facegood.load_takes(root, rig)
    return format_description(describe(takes, rig))


if __name__ == "__main__":
    import sys

    print(report(*sys.argv[1:2]))
