//! The output-space projection of the fidelity correction: where the networks still miss an
//! edit, one frame's weights are moved the least (minimum norm) that makes the rig measure the
//! target controls, by damped Gauss-Newton with weights kept in [0, 1].
//!
//! A session's drag re-projects every edited frame of the cluster on each step (a few hundred
//! frames, two or three iterations each), so a [`Projector`] keeps every buffer from one frame
//! and iteration to the next: the arithmetic is that of a plain implementation, without its
//! small allocations, which cost more than the arithmetic.

use ndarray::{Array1, Array2, ArrayView1};

use super::controls::{ControlRig, Linearisation};

/// Gauss-Newton steps per frame.
const ITERATIONS: usize = 12;
/// Stop once every control is within half this distance of its goal (cm).
pub(crate) const TOLERANCE_CM: f32 = 0.01;
/// Step lengths the line search tries, in order.
const ALPHAS: [f64; 4] = [1.0, 0.5, 0.25, 0.125];
/// Step lengths a hold's line search tries: down to 1/64, since a held control coupled to a
/// met one through a shared landmark (the lip gap to the upper lip's protrusion) may improve
/// only on a short step; with 1/8 the shortest, three frames of a mouth held shut under an
/// upper-lip edit found none and opened 0.77 cm between neighbours held at 0.37 (a
/// reviewer's find).
const HOLD_ALPHAS: [f64; 7] = [1.0, 0.5, 0.25, 0.125, 0.0625, 0.03125, 0.015625];
/// Gauss-Newton steps of a hold ([`Projector::hold`]).
const HOLD_ITERATIONS: usize = 4;
/// A hold stops once every held control is within this distance of its goal (cm).
const HOLD_TOLERANCE_CM: f64 = 0.02;
/// How softly a hold holds: the step minimises `|Δw|² + Σ r_i² / D_i` (it solves `J Jᵀ + D`),
/// with this as `D` on the held rows (a held control's squared miss in cm² weighs 1/0.01 = 100
/// times the squared change of the weights) and 1e-6 on the met ones. Soft, so that a held
/// control the edit cannot leave where it was (a closed mouth moves its corners) gives way
/// instead of pulling the weights far.
const HOLD_SOFTNESS: f64 = 0.01;
/// How far a hold's step may take the met controls from their goals (cm); a last projection
/// brings them back within half the tolerance. Held to half the tolerance at every step, a
/// met distance leaves room only for short steps (moving a corner across its gap lengthens it).
const HOLD_STEP_SLACK_CM: f64 = 4.0 * TOLERANCE_CM as f64;
/// How far a hold may move a weight from where it started when the caller bounds it
/// ([`Projector::hold`]'s `reach`): no bound.
pub(crate) const HOLD_REACH_WHOLE: f64 = 1.0;

/// Reusable buffers for projecting frames one after the other.
#[derive(Debug, Default)]
pub(crate) struct Projector {
    lin: Linearisation,
    /// A hold's own: its shapes differ from the projection's, and a buffer whose shape
    /// changes is allocated anew.
    hold_lin: Linearisation,
    /// A hold's controls (the met ones, then the held) and their goals.
    hold_ks: Vec<usize>,
    hold_goal: Vec<f64>,
    /// A hold's met controls' misses before it, and the weights it started from.
    hold_first: Vec<f64>,
    hold_start: Array1<f32>,
    /// Per channel moved, the bounds its steps keep it in: [0, 1], and for a hold within its
    /// reach of where it started.
    bounds: Vec<(f64, f64)>,
    values: Vec<f64>,
    dist_r: Vec<f64>,
    /// The two candidate directions' steps, weights and controls after their line search.
    steps: [Step; 2],
    hold_step: Step,
    candidates: [Array1<f32>; 2],
    candidate_values: [Vec<f64>; 2],
}

/// One direction's minimum-norm step and its scratch.
#[derive(Debug, Default)]
struct Step {
    delta: Vec<f64>,
    active: Vec<bool>,
    /// `(m, n)` row-major: the Jacobian with the pinned channels' columns zeroed.
    j_act: Vec<f64>,
    /// `(m, m)` row-major.
    gram: Vec<f64>,
    rhs: Vec<f64>,
    y: Vec<f64>,
}

impl Projector {
    /// After controls `ks` met `goal` (or came as close as they can), moves `w[chans]` so that
    /// the controls `held` come back toward `held_goal` (a smile should not open the mouth):
    /// Gauss-Newton on the distances, the met controls' rows hard and the held ones' soft
    /// ([`HOLD_SOFTNESS`]), each step kept only if it brings the held controls closer and
    /// leaves each met one within [`HOLD_STEP_SLACK_CM`] of its goal (or as far as it was);
    /// then `project` takes them back within half the tolerance (or as far as each was), and
    /// where it cannot, the hold is undone. No weight moves more than `reach` from where the
    /// hold found it (why: `EditState::hold_the_others`). Returns whether `w` changed.
    pub fn hold(&mut self, rig: &ControlRig, w: &mut Array1<f32>, (ks, goal): (&[usize], &[f64]), (held, held_goal): (&[usize], &[f64]), (chans, reach): (&[usize], f64)) -> bool {
        let m = ks.len();
        self.hold_ks.clear();
        self.hold_ks.extend(ks.iter().chain(held));
        self.hold_goal.clear();
        self.hold_goal.extend(goal.iter().chain(held_goal));
        self.values.clear();
        self.values.resize(self.hold_ks.len(), 0.0);
        rig.values_into(w.view(), &self.hold_ks, &mut self.values);
        let tolerance = f64::from(TOLERANCE_CM);
        // Per met control, how far it was from its goal: a step may take it no farther than
        // that or the slack, and the hold ends no farther than that or half the tolerance.
        self.hold_first.clear();
        self.hold_first.extend(goal.iter().zip(&self.values).map(|(g, v)| (g - v).abs()));
        self.hold_start.clone_from(w);
        self.bounds.clear();
        self.bounds.extend(chans.iter().map(|&c| ((f64::from(w[c]) - reach).max(0.0), (f64::from(w[c]) + reach).min(1.0))));
        // The met controls are held where they are: one pushed on toward a goal it cannot
        // reach (a lid already shut) would take every step.
        self.hold_goal[..m].copy_from_slice(&self.values[..m]);
        let mut moved = false;
        for _ in 0..HOLD_ITERATIONS {
            let now = Miss::of(held_goal, &self.values[m..]);
            if now.max <= HOLD_TOLERANCE_CM {
                break;
            }
            rig.distance_derivatives(w.view(), &self.hold_ks, chans, &mut self.hold_lin);
            self.dist_r.clear();
            self.dist_r.extend(self.hold_goal.iter().zip(&self.values).map(|(g, v)| g - v));
            if !self.hold_step.bounded_soft((w.view(), chans, &self.bounds), &self.hold_lin.dist_j, &self.dist_r, m) {
                break;
            }
            let (cand, values) = (&mut self.candidates[1], &mut self.candidate_values[1]);
            cand.clone_from(w);
            values.resize(self.hold_ks.len(), 0.0);
            let first = &self.hold_first;
            let closer = |values: &[f64]| (within(&values[..m], goal, first, HOLD_STEP_SLACK_CM) && Miss::of(held_goal, &values[m..]).sum_sq < now.sum_sq).then_some(());
            if line_search(rig, w, (&mut *cand, values.as_mut_slice()), (&self.hold_ks, chans, &self.bounds), (&self.hold_step.delta, &HOLD_ALPHAS), closer).is_none() {
                break;
            }
            std::mem::swap(w, cand);
            std::mem::swap(&mut self.values, values);
            moved = true;
        }
        // `values` holds the controls of `w` for `ks` first, as after `project`.
        self.values.truncate(m);
        if moved && !within(&self.values, goal, &self.hold_first, tolerance / 2.0) {
            self.project(rig, w, ks, chans, goal);
            if !within(&self.values, goal, &self.hold_first, tolerance / 2.0) {
                // The projection could not take them back: the hold would cost the edit.
                w.assign(&self.hold_start);
                rig.values_into(w.view(), ks, &mut self.values);
                return false;
            }
        }
        moved
    }

    /// Moves `w[chans]` toward controls `ks` reaching `goal`: damped Gauss-Newton with step
    /// halving (the distances are not smooth where lips meet), following the distances
    /// themselves; where that leaves a goal unmet, on from there with each iteration trying
    /// two directions: scale the gap vectors (linear, fast far from the goal) or follow the
    /// distances; the better after its line search wins, the first on a tie. Returns false
    /// when nothing changed.
    ///
    /// The distances come first because the gap vectors' direction asks for the start's gap
    /// directions too, and meeting those takes channels the distances barely measure: one
    /// frame met a raised inner brow with `browDownLeft` at 1 where its neighbours, a hair
    /// apart, kept it at 0 (a reviewer's find). It stays for the goals the distances alone
    /// miss (a mouth closing through the lips' meeting point).
    pub fn project(&mut self, rig: &ControlRig, w: &mut Array1<f32>, ks: &[usize], chans: &[usize], goal: &[f64]) -> bool {
        let moved = self.descend(rig, w, (ks, chans, goal), false);
        if Miss::of(goal, &self.values).max <= f64::from(TOLERANCE_CM) / 2.0 {
            return moved;
        }
        self.descend(rig, w, (ks, chans, goal), true) || moved
    }

    /// [`Self::project`] following the distances alone, even where they leave a goal unmet:
    /// a frame held beside an edit need not keep the start's gap directions (why:
    /// `EditState::hold_frame`).
    pub fn project_distances(&mut self, rig: &ControlRig, w: &mut Array1<f32>, ks: &[usize], chans: &[usize], goal: &[f64]) -> bool {
        self.descend(rig, w, (ks, chans, goal), false)
    }

    /// The Gauss-Newton iterations of [`Self::project`], with or without the gap vectors'
    /// direction.
    fn descend(&mut self, rig: &ControlRig, w: &mut Array1<f32>, (ks, chans, goal): (&[usize], &[usize], &[f64]), gaps: bool) -> bool {
        self.values.clear();
        self.values.resize(ks.len(), 0.0);
        for (c, v) in self.candidates.iter_mut().zip(&mut self.candidate_values) {
            c.clone_from(w);
            v.clone_from(&self.values);
        }
        rig.values_into(w.view(), ks, &mut self.values);
        self.bounds.clear();
        self.bounds.resize(chans.len(), (0.0, 1.0));
        let mut moved = false;
        for _ in 0..ITERATIONS {
            let now = Miss::of(goal, &self.values);
            if now.max <= f64::from(TOLERANCE_CM) / 2.0 {
                break;
            }
            rig.linearise(w.view(), ks, chans, goal, &mut self.lin);
            self.dist_r.clear();
            self.dist_r.extend(goal.iter().zip(&self.values).map(|(g, v)| g - v));
            let found = [
                gaps && self.steps[0].bounded((w.view(), chans, &self.bounds), &self.lin.gap_j, &self.lin.gap_r),
                self.steps[1].bounded((w.view(), chans, &self.bounds), &self.lin.dist_j, &self.dist_r),
            ];
            let mut best: Option<(Miss, usize)> = None;
            for i in (0..2).filter(|i| found[*i]) {
                let step = &self.steps[i].delta;
                let better = |values: &[f64]| Some(Miss::of(goal, values)).filter(|e| e.better_than(&now));
                let tried = line_search(rig, w, (&mut self.candidates[i], &mut self.candidate_values[i]), (ks, chans, &self.bounds), (step, &ALPHAS), better);
                if let Some(e) = tried.filter(|e| best.is_none_or(|(b, _)| e.better_than(&b))) {
                    best = Some((e, i));
                }
            }
            let Some((_, i)) = best else { break };
            std::mem::swap(w, &mut self.candidates[i]);
            std::mem::swap(&mut self.values, &mut self.candidate_values[i]);
            moved = true;
        }
        moved
    }

    /// The controls of the last projected frame's weights, in the order of its `ks`.
    pub fn values(&self) -> &[f64] {
        &self.values
    }

    /// Whether the last projection left some control above its goal by more than the
    /// tolerance: a lid or a mouth more open than asked.
    pub fn left_above(&self, goal: &[f64]) -> bool {
        self.values.iter().zip(goal).any(|(v, g)| v - g > f64::from(TOLERANCE_CM) / 2.0)
    }
}

/// Whether every control of `values` is within `bound` of its goal, or no farther than it was
/// (`first`).
fn within(values: &[f64], goal: &[f64], first: &[f64], bound: f64) -> bool {
    values.iter().zip(goal).zip(first).all(|((v, g), f)| (v - g).abs() <= f.max(bound))
}

/// How far a frame's controls are from their goals: the worst miss first, then the sum of
/// squares. The sum breaks ties, so that a control that cannot move (an unreachable target,
/// its channels at their bounds) does not stop the others converging: with the worst miss
/// alone, no step could beat it.
#[derive(Debug, Clone, Copy)]
struct Miss {
    max: f64,
    sum_sq: f64,
}

impl Miss {
    fn of(goal: &[f64], values: &[f64]) -> Miss {
        goal.iter().zip(values).fold(Miss { max: 0.0, sum_sq: 0.0 }, |m, (g, v)| Miss { max: m.max.max((g - v).abs()), sum_sq: m.sum_sq + (g - v) * (g - v) })
    }

    fn better_than(&self, other: &Miss) -> bool {
        self.max < other.max || (self.max == other.max && self.sum_sq < other.sum_sq)
    }
}

/// Writes into `cand` the first of `alphas` · Δw (each channel clamped to its `bounds`) that
/// `accept` takes, given its controls `ks` (left in `values`), and returns what `accept` said.
/// Only `cand[chans]` is written: the other channels equal `w`'s already, since a projection
/// starts every candidate as a copy of `w` and changes `chans` alone.
fn line_search<T>(rig: &ControlRig, w: &Array1<f32>, (cand, values): (&mut Array1<f32>, &mut [f64]), (ks, chans, bounds): (&[usize], &[usize], &[(f64, f64)]), (step, alphas): (&[f64], &[f64]), accept: impl Fn(&[f64]) -> Option<T>) -> Option<T> {
    alphas.iter().find_map(|alpha| {
        for ((j, &c), &(lo, hi)) in chans.iter().enumerate().zip(bounds) {
            cand[c] = (f64::from(w[c]) + alpha * step[j]).clamp(lo, hi) as f32;
        }
        rig.values_into(cand.view(), ks, values);
        accept(values)
    })
}

impl Step {
    /// The minimum-norm step `Δw = Jᵀ (J Jᵀ + λI)⁻¹ r` into `self.delta`, over the channels not
    /// pinned at a bound (of `free`'s, per channel) they would be pushed past (an active set,
    /// refined a few times; it only ever shrinks, so the pinned columns are zeroed in place).
    /// False when the system is singular or no channel is free.
    fn bounded(&mut self, free: (ArrayView1<f32>, &[usize], &[(f64, f64)]), jac: &Array2<f64>, resid: &[f64]) -> bool {
        self.bounded_soft(free, jac, resid, resid.len())
    }

    /// [`Self::bounded`] with the rows from `soft` on held softly: `D` in `J Jᵀ + D` is
    /// [`HOLD_SOFTNESS`] there (the minimiser of `|Δw|² + Σ (J_i Δw − r_i)² / D_i`).
    fn bounded_soft(&mut self, (w, chans, bounds): (ArrayView1<f32>, &[usize], &[(f64, f64)]), jac: &Array2<f64>, resid: &[f64], soft: usize) -> bool {
        let (m, n) = (resid.len(), chans.len());
        if n == 0 {
            return false; // every channel locked: no step to take
        }
        self.j_act.clear();
        match jac.as_slice() {
            Some(all) => self.j_act.extend_from_slice(all),
            None => self.j_act.extend(jac.iter()),
        }
        self.active.clear();
        self.active.resize(n, true);
        self.delta.clear();
        self.delta.resize(n, 0.0);
        for _ in 0..4 {
            self.gram_of_active(m, n);
            (soft..m).for_each(|d| self.gram[d * m + d] += HOLD_SOFTNESS - 1e-6);
            self.rhs.clear();
            self.rhs.extend_from_slice(resid);
            if !solve(&mut self.gram, &mut self.rhs, &mut self.y) {
                return false;
            }
            // Δw = Σ_i y_i J_i, one contiguous row of J at a time.
            self.delta.fill(0.0);
            for (row, y) in self.j_act.chunks_exact(n).zip(&self.y) {
                self.delta.iter_mut().zip(row).for_each(|(d, j)| *d += j * y);
            }
            let mut changed = false;
            for ((j, &c), &(lo, hi)) in chans.iter().enumerate().zip(bounds) {
                let v = f64::from(w[c]);
                let pinned = (v <= lo && self.delta[j] < 0.0) || (v >= hi && self.delta[j] > 0.0);
                if self.active[j] && pinned {
                    self.active[j] = false;
                    self.j_act.iter_mut().skip(j).step_by(n).for_each(|v| *v = 0.0);
                    changed = true;
                }
            }
            if !changed {
                break;
            }
        }
        true
    }

    /// `J Jᵀ + 1e-6 I` of the active columns into `self.gram`, by row dot products: a general
    /// matrix product allocates and packs buffers that cost more than these few rows' arithmetic.
    fn gram_of_active(&mut self, m: usize, n: usize) {
        self.gram.clear();
        self.gram.resize(m * m, 0.0);
        for r in 0..m {
            for c in 0..=r {
                let v = dot(&self.j_act[r * n..(r + 1) * n], &self.j_act[c * n..(c + 1) * n]);
                self.gram[r * m + c] = v;
                self.gram[c * m + r] = v;
            }
        }
        (0..m).for_each(|d| self.gram[d * m + d] += 1e-6);
    }
}

/// `Σ a·b` in four interleaved sums (one chain of dependent adds would wait on each add).
fn dot(a: &[f64], b: &[f64]) -> f64 {
    let mut acc = [0.0f64; 4];
    let (ca, cb) = (a.chunks_exact(4), b.chunks_exact(4));
    let tail: f64 = ca.remainder().iter().zip(cb.remainder()).map(|(x, y)| x * y).sum();
    for (x, y) in ca.zip(cb) {
        (0..4).for_each(|l| acc[l] += x[l] * y[l]);
    }
    (acc[0] + acc[1]) + (acc[2] + acc[3]) + tail
}

/// Solves the small dense system `a x = b` (`a` row-major, `(len b, len b)`) into `x` by
/// Gaussian elimination with partial pivoting (`a` and `b` are overwritten); false when `a` is
/// singular.
fn solve(a: &mut [f64], b: &mut [f64], x: &mut Vec<f64>) -> bool {
    let n = b.len();
    for i in 0..n {
        let Some(p) = (i..n).max_by(|x, y| a[x * n + i].abs().total_cmp(&a[y * n + i].abs())) else { return false };
        if a[p * n + i].abs() < 1e-12 {
            return false;
        }
        if p != i {
            (0..n).for_each(|j| a.swap(i * n + j, p * n + j));
            b.swap(i, p);
        }
        for r in i + 1..n {
            let f = a[r * n + i] / a[i * n + i];
            for j in i..n {
                a[r * n + j] -= f * a[i * n + j];
            }
            b[r] -= f * b[i];
        }
    }
    x.clear();
    x.resize(n, 0.0);
    for i in (0..n).rev() {
        let s: f64 = (i + 1..n).map(|j| a[i * n + j] * x[j]).sum();
        x[i] = (b[i] - s) / a[i * n + i];
    }
    true
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn solve_matches_a_known_system_and_refuses_a_singular_one() {
        let mut a = vec![2.0, 1.0, 1.0, 3.0];
        let (mut b, mut x) = (vec![3.0, 5.0], Vec::new());
        assert!(solve(&mut a, &mut b, &mut x));
        assert!((x[0] - 0.8).abs() < 1e-12 && (x[1] - 1.4).abs() < 1e-12, "{x:?}");
        let mut singular = vec![1.0, 2.0, 2.0, 4.0];
        assert!(!solve(&mut singular, &mut [1.0, 2.0], &mut x));
    }

    #[test]
    fn a_hold_brings_a_held_control_back_and_keeps_the_met_one() {
        // On the reference rig: a smile met on the left corner, with the jaw opened too (as
        // the networks couple them); the lip gap is held at its value without the jaw.
        let Some((bundle, _)) = crate::pipeline::testutil::default_bundle() else { return };
        let rig = ControlRig::from_bundle(&bundle);
        let chan = |name: &str| bundle.channels.iter().position(|c| c == name).unwrap();
        let (corner, gap) = (rig.index("lip_corner_left").unwrap(), rig.index("lips_inner_vertical").unwrap());
        let mut w = Array1::zeros(bundle.channels.len());
        w[chan("mouthSmileLeft")] = 0.6;
        let mut held_goal = [0.0];
        rig.values_into(w.view(), &[gap], &mut held_goal);
        w[chan("jawOpen")] = 0.3;
        let mut goal = [0.0];
        rig.values_into(w.view(), &[corner], &mut goal);
        let mut open = [0.0];
        rig.values_into(w.view(), &[gap], &mut open);
        assert!(open[0] - held_goal[0] > 0.1, "the jaw should open the gap: {open:?} vs {held_goal:?}");
        let chans: Vec<usize> = (0..bundle.channels.len()).collect();
        let mut p = Projector::default();
        assert!(p.hold(&rig, &mut w, (&[corner], &goal), (&[gap], &held_goal), (&chans, HOLD_REACH_WHOLE)));
        let (mut now_gap, mut now_corner) = ([0.0], [0.0]);
        rig.values_into(w.view(), &[gap], &mut now_gap);
        rig.values_into(w.view(), &[corner], &mut now_corner);
        assert!((now_gap[0] - held_goal[0]).abs() <= HOLD_TOLERANCE_CM, "gap {now_gap:?}, held at {held_goal:?}");
        assert!((now_corner[0] - goal[0]).abs() <= f64::from(TOLERANCE_CM) / 2.0, "corner {now_corner:?}, met at {goal:?}");
        assert!(w.iter().all(|v| (0.0..=1.0).contains(v)));
    }

    #[test]
    fn a_pinned_channel_takes_no_step_past_its_bound() {
        // Two channels raise one residual equally; the first sits at 1 and may not rise.
        let jac = Array2::from_shape_vec((1, 2), vec![1.0, 1.0]).unwrap();
        let w = Array1::from_vec(vec![1.0f32, 0.5]);
        let mut step = Step::default();
        assert!(step.bounded((w.view(), &[0, 1], &[(0.0, 1.0); 2]), &jac, &[0.2]));
        assert_eq!(step.delta[0], 0.0);
        assert!((step.delta[1] - 0.2).abs() < 1e-5, "{:?}", step.delta);
    }
}
