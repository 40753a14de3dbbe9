//! Eq. (5) at one linearization, `min dx'dx / 2 + lin'dx  s.t.  A1 dx = b1,  A2 dx <= b2`, and
//! how it is solved.
//!
//! Successive linearizations of one preshape solve differ little, and so do the inequality rows
//! that hold with equality at their optima (the joints at a limit, the links at their clearance).
//! So each linearization first takes the rows that were active at the previous one as a guess,
//! solves the equality-constrained problem in closed form (`dx = A_E' nu - lin`,
//! `(A_E A_E') nu = b_E + A_E lin`, with `A_E` the equality rows plus the guessed ones), and
//! accepts `dx` only when it satisfies the optimality conditions of the whole QP: every other
//! inequality holds and every guessed row's multiplier is non-negative. A convex QP's optimality
//! conditions are sufficient, so an accepted `dx` is the QP's own optimum, not an approximation.
//! When a guess fails, it is corrected (each correction drops the rows with a negative multiplier
//! and takes in the most violated row), from the guess and then, if its rows turn out dependent,
//! from no rows; when that does not settle within [`MAX_CORRECTIONS`], Clarabel solves the QP,
//! which also decides infeasibility. Solved either way, the active rows are remembered for the
//! next linearization. On the planning benchmark 99.8% of the chosen preshapes' linearizations
//! are solved in closed form; Clarabel's share is mostly the linearizations it proves infeasible.

use clarabel::algebra::CscMatrix;
use clarabel::solver::{DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus, SupportedConeT};
use nalgebra::{DMatrix, DVector};

/// Which inequality a row is, stable across the linearizations of one solve.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum RowKey {
    /// Actuated joint `a` at its upper limit.
    Upper(usize),
    /// Actuated joint `a` at its lower limit.
    Lower(usize),
    /// Link `link` at its clearance from body `body` of the keep-out list.
    Clearance { link: usize, body: usize },
}

/// How a QP of eq. (5) ended without a step.
pub(super) enum QpEnd {
    /// Its constraints admit no step.
    Infeasible,
    /// Clarabel could not solve it.
    Failed(String),
}

/// How a linearization's step was found.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum SolvedBy {
    /// In closed form on a working set that passed the optimality check.
    ActiveSet,
    /// By Clarabel.
    Clarabel,
}

/// How correcting a working set ended.
enum Settle {
    /// Its optimum passed the optimality check: the step and the working set.
    Optimal(Vec<f64>, Vec<usize>),
    /// Its rows became dependent, or more than the unknowns.
    Dependent,
    /// The corrections ran out (as they do on an infeasible linearization).
    Unsettled,
}

/// How far a step may exceed an inequality row, or a guessed row's multiplier fall below zero,
/// and still count as meeting it, relative to `1 + |b|` (Clarabel's own feasibility tolerance).
const KKT_TOL: f64 = 1e-9;

/// Corrections of a failed guess before Clarabel takes the linearization.
const MAX_CORRECTIONS: usize = 10;

/// Eq. (5) at one linearization, in `dx = [dp_h; dphi_h; dq]` (`nx` columns): the equality rows
/// first (`A1 dx = b1`), then the inequality rows (`A2 dx <= b2`), each dense.
pub(super) struct Linearized {
    nx: usize,
    /// Row-major `[A1; A2]`.
    a: Vec<f64>,
    b: Vec<f64>,
    /// The inequality rows' keys, in order.
    keys: Vec<RowKey>,
    n_eq: usize,
}

impl Linearized {
    pub(super) fn new(nx: usize) -> Self {
        Self { nx, a: Vec::new(), b: Vec::new(), keys: Vec::new(), n_eq: 0 }
    }

    /// Adds the equality row `a^T dx = rhs`. All equality rows come before the first inequality.
    pub(super) fn push_equality(&mut self, a: impl Iterator<Item = (usize, f64)>, rhs: f64) {
        debug_assert!(self.keys.is_empty(), "the equality rows come first");
        self.push(a, rhs);
        self.n_eq += 1;
    }

    /// Adds the inequality row `a^T dx <= rhs`.
    pub(super) fn push_inequality(&mut self, key: RowKey, a: impl Iterator<Item = (usize, f64)>, rhs: f64) {
        self.push(a, rhs);
        self.keys.push(key);
    }

    fn push(&mut self, a: impl Iterator<Item = (usize, f64)>, rhs: f64) {
        let start = self.a.len();
        self.a.resize(start + self.nx, 0.0);
        for (col, v) in a {
            self.a[start + col] += v;
        }
        self.b.push(rhs);
    }

    fn row(&self, i: usize) -> &[f64] {
        &self.a[i * self.nx..(i + 1) * self.nx]
    }

    /// Solves `min dx'dx / 2 + lin'dx` subject to the rows; `guess`: the rows active at the
    /// previous linearization, replaced by the rows active at this one's optimum.
    pub(super) fn solve(&self, lin: &[f64], guess: &mut Vec<RowKey>) -> Result<(Vec<f64>, SolvedBy), QpEnd> {
        if let Some((dx, active)) = self.active_set(lin, guess) {
            *guess = active;
            return Ok((dx, SolvedBy::ActiveSet));
        }
        let (dx, active) = self.clarabel(lin)?;
        *guess = active;
        Ok((dx, SolvedBy::Clarabel))
    }

    /// The optimum on the working set that starts at `guess` (or, when that set's rows are
    /// dependent, at none), if one passes the optimality check within [`MAX_CORRECTIONS`]
    /// corrections.
    fn active_set(&self, lin: &[f64], guess: &[RowKey]) -> Option<(Vec<f64>, Vec<RowKey>)> {
        let start: Vec<usize> = (0..self.keys.len()).filter(|&i| guess.contains(&self.keys[i])).collect();
        let settled = match self.settle(lin, start.clone()) {
            Settle::Dependent if !start.is_empty() => self.settle(lin, Vec::new()),
            other => other,
        };
        let Settle::Optimal(dx, working) = settled else { return None };
        Some((dx, working.iter().map(|&i| self.keys[i]).collect()))
    }

    /// Corrects the working set until its optimum passes the optimality check: each round drops
    /// the rows whose multiplier is negative and takes in the most violated row.
    fn settle(&self, lin: &[f64], mut working: Vec<usize>) -> Settle {
        for _ in 0..=MAX_CORRECTIONS {
            let Some((dx, nu)) = self.on_working_set(lin, &working) else { return Settle::Dependent };
            // Multipliers of the working rows: `mu = -nu` (stationarity `dx + lin + A_E' lambda = 0`).
            let scale = 1.0 + nu.iter().fold(0.0f64, |m, v| m.max(v.abs()));
            let leaving: Vec<usize> =
                working.iter().enumerate().filter(|(k, _)| nu[self.n_eq + k] > KKT_TOL * scale).map(|(_, &i)| i).collect();
            let entering = (0..self.keys.len())
                .filter(|i| !working.contains(i))
                .map(|i| {
                    let (lhs, rhs) = (dot(self.row(self.n_eq + i), &dx), self.b[self.n_eq + i]);
                    (i, (lhs - rhs) / (1.0 + rhs.abs()))
                })
                .filter(|(_, excess)| *excess > KKT_TOL)
                .max_by(|a, b| a.1.total_cmp(&b.1));
            if leaving.is_empty() && entering.is_none() {
                return Settle::Optimal(dx.as_slice().to_vec(), working);
            }
            working.retain(|i| !leaving.contains(i));
            working.extend(entering.map(|(i, _)| i));
            working.sort_unstable();
        }
        Settle::Unsettled
    }

    /// The optimum with the equality rows and the inequality rows `working` (indices among the
    /// inequalities) held as equalities: `dx` and the multipliers' negatives `nu`. `None` when
    /// those rows are dependent or more than the unknowns, or the solve is inaccurate.
    fn on_working_set(&self, lin: &[f64], working: &[usize]) -> Option<(DVector<f64>, DVector<f64>)> {
        let rows: Vec<usize> = (0..self.n_eq).chain(working.iter().map(|i| self.n_eq + i)).collect();
        let m = rows.len();
        if m > self.nx {
            return None;
        }
        let c = DVector::from_column_slice(lin);
        if m == 0 {
            return Some((-c, DVector::zeros(0)));
        }
        let a = DMatrix::from_fn(m, self.nx, |r, col| self.row(rows[r])[col]);
        let b = DVector::from_fn(m, |r, _| self.b[rows[r]]);
        let gram = &a * a.transpose();
        let nu = gram.cholesky()?.solve(&(&b + &a * &c));
        let dx = a.transpose() * &nu - c;
        let residual = &a * &dx - &b;
        let accurate = residual.iter().zip(b.iter()).all(|(r, b)| r.abs() <= KKT_TOL * (1.0 + b.abs()));
        (accurate && dx.iter().chain(nu.iter()).all(|v| v.is_finite())).then_some((dx, nu))
    }

    /// Solves the QP with Clarabel: the step and the inequality rows active at it (dual above
    /// slack).
    fn clarabel(&self, lin: &[f64]) -> Result<(Vec<f64>, Vec<RowKey>), QpEnd> {
        let m = self.b.len();
        let (mut rows, mut cols, mut vals) = (Vec::new(), Vec::new(), Vec::new());
        for r in 0..m {
            for (col, &v) in self.row(r).iter().enumerate().filter(|(_, v)| **v != 0.0) {
                rows.push(r);
                cols.push(col);
                vals.push(v);
            }
        }
        let a = CscMatrix::new_from_triplets(m, self.nx, rows, cols, vals);
        let p = CscMatrix::identity(self.nx);
        let cones = [SupportedConeT::ZeroConeT(self.n_eq), SupportedConeT::NonnegativeConeT(self.keys.len())];
        // Without iterative refinement: on these small, well-scaled systems it changed no status
        // and no chosen grasp of the planning benchmark, and took about a third of the time.
        let settings = DefaultSettingsBuilder::default().verbose(false).iterative_refinement_enable(false).build().expect("valid settings");
        let mut solver =
            DefaultSolver::new(&p, lin, &a, &self.b, &cones, settings).map_err(|e| QpEnd::Failed(format!("Clarabel setup: {e}")))?;
        solver.solve();
        let sol = &mut solver.solution;
        match sol.status {
            SolverStatus::Solved | SolverStatus::AlmostSolved => {
                let active = (0..self.keys.len()).filter(|&i| sol.z[self.n_eq + i] > sol.s[self.n_eq + i]).map(|i| self.keys[i]).collect();
                Ok((std::mem::take(&mut sol.x), active))
            }
            SolverStatus::PrimalInfeasible | SolverStatus::AlmostPrimalInfeasible => Err(QpEnd::Infeasible),
            other => Err(QpEnd::Failed(format!("Clarabel: {other:?}"))),
        }
    }
}

fn dot(a: &[f64], b: &DVector<f64>) -> f64 {
    a.iter().zip(b.iter()).map(|(x, y)| x * y).sum()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A random QP of the shape of eq. (5): `n_eq` equality rows, `n_in` inequality rows, some of
    /// them binding at the unconstrained optimum.
    fn qp(seed: u64, nx: usize, n_eq: usize, n_in: usize) -> (Linearized, Vec<f64>) {
        let mut s = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
        let mut u = move || {
            s ^= s >> 12;
            s ^= s << 25;
            s ^= s >> 27;
            (s.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
        };
        let mut l = Linearized::new(nx);
        for _ in 0..n_eq {
            let row: Vec<f64> = (0..nx).map(|_| u()).collect();
            l.push_equality(row.into_iter().enumerate(), u());
        }
        for i in 0..n_in {
            let row: Vec<f64> = (0..nx).map(|_| u()).collect();
            l.push_inequality(RowKey::Upper(i), row.into_iter().enumerate(), 0.3 * u() + 0.4);
        }
        let lin = (0..nx).map(|_| u()).collect();
        (l, lin)
    }

    fn objective(x: &[f64], lin: &[f64]) -> f64 {
        x.iter().zip(lin).map(|(a, c)| 0.5 * a * a + c * a).sum()
    }

    /// The largest violation of a row by `x`.
    fn violation(l: &Linearized, x: &[f64]) -> f64 {
        (0..l.b.len())
            .map(|i| {
                let v = l.row(i).iter().zip(x).map(|(a, b)| a * b).sum::<f64>() - l.b[i];
                if i < l.n_eq { v.abs() } else { v.max(0.0) }
            })
            .fold(0.0, f64::max)
    }

    #[test]
    fn the_active_set_step_is_clarabels_optimum_whenever_it_is_taken() {
        let (mut taken, mut compared) = (0, 0);
        for seed in 0..200 {
            let (l, lin) = qp(seed, 19, 9, 26);
            let Ok((reference, active)) = l.clarabel(&lin) else { continue };
            compared += 1;
            // From the right guess, from no guess, from a wrong one.
            for guess in [active.clone(), Vec::new(), vec![RowKey::Upper(0), RowKey::Upper(1)]] {
                if let Some((dx, _)) = l.active_set(&lin, &guess) {
                    taken += 1;
                    // Feasible, and no worse than Clarabel's optimum (on the nearly degenerate
                    // seeds, where many rows bind, Clarabel's own step is the less accurate one).
                    assert!(violation(&l, &dx) < 1e-9, "seed {seed}: violation {:e}", violation(&l, &dx));
                    let (mine, its) = (objective(&dx, &lin), objective(&reference, &lin));
                    assert!(mine <= its + 1e-8 * (1.0 + its.abs()), "seed {seed}: objective {mine} above Clarabel's {its}");
                    let diff = dx.iter().zip(&reference).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
                    assert!(diff < 1e-4, "seed {seed}: closed-form step differs from Clarabel's by {diff:e}");
                }
            }
            let mut guess = active.clone();
            let (_, by) = l.solve(&lin, &mut guess).unwrap_or_else(|_| panic!("seed {seed} solves"));
            assert_eq!(by, SolvedBy::ActiveSet, "seed {seed}: Clarabel's own active rows are a guess that passes");
            assert_eq!(guess, active, "seed {seed}");
        }
        assert!(compared > 100 && taken > compared, "compared {compared}, taken {taken}");
    }

    #[test]
    fn an_infeasible_linearization_goes_to_clarabel_and_is_reported_infeasible() {
        let mut l = Linearized::new(3);
        l.push_equality([(0, 1.0)].into_iter(), 1.0);
        l.push_inequality(RowKey::Upper(0), [(0, 1.0)].into_iter(), 0.5);
        let mut guess = vec![RowKey::Upper(0)];
        assert!(matches!(l.solve(&[0.0; 3], &mut guess), Err(QpEnd::Infeasible)));
    }
}
