// Demo takes, synthesised here (no captured data): a talking, blinking face as ARKit weights.
//
// Speech is a chain of syllables: the jaw opens and closes at 3–5 Hz, some syllables start on a
// bilabial (lips pressed, mouthClose up), some are rounded (funnel/pucker). Phrases are separated by
// pauses, blinks come every 2–5 s, brows lift on stressed syllables and a slow smile drifts in and
// out. A seeded generator makes every take reproducible; the tests regenerate the same take in Node.

export const CHANNELS = [
  'eyeBlinkLeft', 'eyeLookDownLeft', 'eyeLookInLeft', 'eyeLookOutLeft', 'eyeLookUpLeft',
  'eyeSquintLeft', 'eyeWideLeft',
  'eyeBlinkRight', 'eyeLookDownRight', 'eyeLookInRight', 'eyeLookOutRight', 'eyeLookUpRight',
  'eyeSquintRight', 'eyeWideRight',
  'jawForward', 'jawLeft', 'jawRight', 'jawOpen',
  'mouthClose', 'mouthFunnel', 'mouthPucker', 'mouthLeft', 'mouthRight',
  'mouthSmileLeft', 'mouthSmileRight', 'mouthFrownLeft', 'mouthFrownRight',
  'mouthDimpleLeft', 'mouthDimpleRight', 'mouthStretchLeft', 'mouthStretchRight',
  'mouthRollLower', 'mouthRollUpper', 'mouthShrugLower', 'mouthShrugUpper',
  'mouthPressLeft', 'mouthPressRight', 'mouthLowerDownLeft', 'mouthLowerDownRight',
  'mouthUpperUpLeft', 'mouthUpperUpRight',
  'browDownLeft', 'browDownRight', 'browInnerUp', 'browOuterUpLeft', 'browOuterUpRight',
  'cheekPuff', 'cheekSquintLeft', 'cheekSquintRight',
  'noseSneerLeft', 'noseSneerRight',
  'tongueOut',
];
export const ROTATIONS = ['HeadYaw', 'HeadPitch', 'HeadRoll', 'LeftEyeYaw', 'LeftEyePitch', 'LeftEyeRoll',
  'RightEyeYaw', 'RightEyePitch', 'RightEyeRoll'];

/** The demo takes offered by the page. */
export const DEMOS = [
  { id: 'talk-8s', label: 'Talking, 8 s at 60 fps', seconds: 8, fps: 60, seed: 1 },
  { id: 'talk-30s', label: 'Talking with pauses, 30 s at 30 fps', seconds: 30, fps: 30, seed: 2 },
  { id: 'long-10min', label: 'Long take, 10 min at 60 fps', seconds: 600, fps: 60, seed: 3 },
];

// mulberry32: small, fast, seedable.
function rng(seed) {
  let a = seed >>> 0;
  return () => {
    a = (a + 0x6d2b79f5) >>> 0;
    let t = a;
    t = Math.imul(t ^ (t >>> 15), t | 1);
    t ^= t + Math.imul(t ^ (t >>> 7), t | 61);
    return ((t ^ (t >>> 14)) >>> 0) / 4294967296;
  };
}

const smooth = (x) => (x <= 0 ? 0 : x >= 1 ? 1 : x * x * (3 - 2 * x));
// A bump on [0, 1]: 0 at the ends, 1 in the middle.
const bump = (x) => (x <= 0 || x >= 1 ? 0 : Math.sin(Math.PI * x) ** 2);

/**
 * Generates a take: `{fps, names, frames: Float32Array (T × C), timecodes: null}` with the 52 ARKit
 * channels followed by the 9 rotations, like a Live Link Face export.
 */
export function generateDemo({ seconds = 8, fps = 60, seed = 1 } = {}) {
  const T = Math.round(seconds * fps);
  const names = [...CHANNELS, ...ROTATIONS];
  const C = names.length;
  const ix = Object.fromEntries(names.map((n, i) => [n, i]));
  const frames = new Float32Array(T * C);
  const rand = rng(seed);
  const add = (t, name, v) => { frames[t * C + ix[name]] += v; };

  // Syllables: [start s, duration s, open amount, kind], in phrases of 4–12 with 0.4–1.2 s pauses.
  const syll = [];
  for (let time = 0.4; time < seconds - 0.5;) {
    const n = 4 + Math.floor(rand() * 9);
    for (let k = 0; k < n && time < seconds - 0.4; k++) {
      const dur = 0.2 + rand() * 0.12;
      const r = rand();
      syll.push([time, dur, 0.25 + rand() * 0.4, r < 0.3 ? 'bilabial' : r < 0.45 ? 'round' : 'open', k === 0]);
      time += dur;
    }
    time += 0.4 + rand() * 0.8;
  }
  for (const [s0, dur, amp, kind, stressed] of syll) {
    const a = Math.floor(s0 * fps), b = Math.min(T, Math.ceil((s0 + dur) * fps));
    for (let t = a; t < b; t++) {
      const x = (t / fps - s0) / dur;
      const open = amp * bump(x);
      add(t, 'jawOpen', open);
      add(t, 'mouthLowerDownLeft', 0.3 * open);
      add(t, 'mouthLowerDownRight', 0.3 * open);
      add(t, 'mouthUpperUpLeft', 0.15 * open);
      add(t, 'mouthUpperUpRight', 0.15 * open);
      if (kind === 'bilabial' && x < 0.3) {
        // Lips pressed together at the start of the syllable.
        const p = 1 - smooth(x / 0.3);
        add(t, 'mouthPressLeft', 0.35 * p);
        add(t, 'mouthPressRight', 0.35 * p);
        add(t, 'mouthRollLower', 0.15 * p);
      }
      if (kind === 'round') {
        add(t, 'mouthFunnel', 0.45 * bump(x));
        add(t, 'mouthPucker', 0.3 * bump(x));
      }
      if (stressed) {
        add(t, 'browInnerUp', 0.35 * bump(x));
        add(t, 'browOuterUpLeft', 0.25 * bump(x));
        add(t, 'browOuterUpRight', 0.25 * bump(x));
      }
    }
  }
  // Blinks every 2–5 s: 2 frames down, 1 held, 4 up at 30 fps (scaled to fps).
  for (let time = 0.8 + rand() * 1.5; time < seconds - 0.3; time += 2 + rand() * 3) {
    const a = Math.floor(time * fps), len = Math.max(4, Math.round((7 * fps) / 30));
    for (let k = 0; k < len && a + k < T; k++) {
      const x = k / len;
      const v = x < 0.3 ? smooth(x / 0.3) : x < 0.43 ? 1 : 1 - smooth((x - 0.43) / 0.57);
      add(a + k, 'eyeBlinkLeft', 0.95 * v);
      add(a + k, 'eyeBlinkRight', 0.93 * v);
    }
  }
  // Slow components: smile drift, a little squint with it, head sway, tracker noise.
  const ph = [rand() * 6.28, rand() * 6.28, rand() * 6.28];
  for (let t = 0; t < T; t++) {
    const s = t / fps;
    const smile = 0.25 * smooth(0.5 + 0.8 * Math.sin(0.21 * s + ph[0]));
    add(t, 'mouthSmileLeft', smile);
    add(t, 'mouthSmileRight', 0.9 * smile);
    add(t, 'cheekSquintLeft', 0.3 * smile);
    add(t, 'cheekSquintRight', 0.3 * smile);
    add(t, 'eyeSquintLeft', 0.1 + 0.2 * smile);
    add(t, 'eyeSquintRight', 0.1 + 0.2 * smile);
    add(t, 'eyeLookDownLeft', 0.15 + 0.05 * Math.sin(0.5 * s + ph[1]));
    add(t, 'eyeLookDownRight', 0.15 + 0.05 * Math.sin(0.5 * s + ph[1]));
    add(t, 'HeadYaw', 0.08 * Math.sin(0.3 * s + ph[2]));
    add(t, 'HeadPitch', 0.04 * Math.sin(0.17 * s + ph[1]));
    frames[t * C + ix.HeadYaw] = Math.round(frames[t * C + ix.HeadYaw] * 1e4) / 1e4;
    frames[t * C + ix.HeadPitch] = Math.round(frames[t * C + ix.HeadPitch] * 1e4) / 1e4;
    add(t, 'mouthClose', 0.02 + 0.01 * rand());
    add(t, 'jawOpen', 0.01 * rand());
    for (let c = 0; c < CHANNELS.length; c++) {
      const i = t * C + c;
      // Clamped, and quantised to 1e-4 like a tracker export (keeps the JSON of a long take small).
      frames[i] = Math.round(Math.min(1, Math.max(0, frames[i])) * 1e4) / 1e4;
    }
  }
  return { fps, names, frames, timecodes: null };
}
