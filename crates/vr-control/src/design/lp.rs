//! A small sparse LP/QP builder over clarabel: `min 1/2 x'Px + q'x` subject to equality rows
//! `a'x = b` and inequality rows `a'x <= b`.

use clarabel::algebra::CscMatrix;
use clarabel::solver::{DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus, SupportedConeT};

/// One sparse row `a'x` and its right-hand side `b`.
pub(crate) type Row = (Vec<(usize, f64)>, f64);

/// A solution `x` and its duals `z` ([`Problem::solve_with_duals`]).
pub(crate) type Solution = (Vec<f64>, Vec<f64>);

/// Rows and objective of one problem.
#[derive(Debug, Default, Clone)]
pub(crate) struct Problem {
    pub n: usize,
    /// Diagonal of `P` (a diagonal QP), empty for an LP.
    pub p_diag: Vec<f64>,
    /// Entries of `P` above its diagonal, `(row, column, value)` with `row < column` (repeats summed);
    /// only with `p_diag` set.
    pub p_upper: Vec<(usize, usize, f64)>,
    pub q: Vec<f64>,
    /// Solver tolerance (gap and feasibility); 0 for clarabel's default 1e-8.
    pub tolerance: f64,
    eq: Vec<Row>,
    le: Vec<Row>,
    /// Second-order cones of dimension 3: rows `(a_k, b_k)` with `b - A x` in the cone.
    soc: Vec<[Row; 3]>,
}

impl Problem {
    pub fn new(n: usize) -> Self {
        Problem {
            n,
            p_diag: Vec::new(),
            p_upper: Vec::new(),
            q: vec![0.0; n],
            tolerance: 0.0,
            eq: Vec::new(),
            le: Vec::new(),
            soc: Vec::new(),
        }
    }
    pub fn eq(&mut self, row: Vec<(usize, f64)>, b: f64) {
        self.eq.push((row, b));
    }
    pub fn le(&mut self, row: Vec<(usize, f64)>, b: f64) {
        self.le.push((row, b));
    }
    /// `(b_0 - a_0'x, b_1 - a_1'x, b_2 - a_2'x)` in the second-order cone (first entry the norm bound).
    pub fn soc(&mut self, rows: [Row; 3]) {
        self.soc.push(rows);
    }
    /// Solve; `Err` names the solver status unless it is `Solved` or `AlmostSolved`.
    pub fn solve(&self) -> Result<Vec<f64>, String> {
        self.solve_or_infeasible()?.ok_or_else(|| "LP/QP solver ended PrimalInfeasible".to_string())
    }
    /// Solve; `Ok(None)` when the solver proves the constraints infeasible.
    pub fn solve_or_infeasible(&self) -> Result<Option<Vec<f64>>, String> {
        Ok(self.solve_with_duals()?.map(|(x, _)| x))
    }
    /// Solve, with the dual values: `Ok(Some((x, z)))`, `z` one per row in the order of the cones
    /// (the equality rows, then the inequality rows, then the cones' rows, each in the order
    /// added). The Lagrangian is `1/2 x'Px + q'x + z'(Ax - b)`: an inequality row's `z` is
    /// non-negative, an equality row's of either sign. `Ok(None)` when the solver proves the
    /// constraints infeasible.
    pub fn solve_with_duals(&self) -> Result<Option<Solution>, String> {
        let mut b = Vec::with_capacity(self.eq.len() + self.le.len() + 3 * self.soc.len());
        let rows: Vec<&Row> = self.eq.iter().chain(self.le.iter()).chain(self.soc.iter().flatten()).collect();
        b.extend(rows.iter().map(|(_, rhs)| *rhs));
        let a = csc_of_rows(&rows, self.n);
        let p = if self.p_diag.is_empty() {
            CscMatrix::zeros((self.n, self.n))
        } else if self.p_upper.is_empty() {
            CscMatrix::new(self.n, self.n, (0..=self.n).collect(), (0..self.n).collect(), self.p_diag.clone())
        } else {
            // The upper triangle: row r holds (r, r) and the entries (r, c > r).
            let mut rows: Vec<Row> = (0..self.n).map(|j| (vec![(j, self.p_diag[j])], 0.0)).collect();
            for &(r, c, v) in &self.p_upper {
                rows[r].0.push((c, v));
            }
            let refs: Vec<&Row> = rows.iter().collect();
            csc_of_rows(&refs, self.n)
        };
        let mut cones = Vec::new();
        if !self.eq.is_empty() {
            cones.push(SupportedConeT::ZeroConeT(self.eq.len()));
        }
        if !self.le.is_empty() {
            cones.push(SupportedConeT::NonnegativeConeT(self.le.len()));
        }
        cones.extend(self.soc.iter().map(|_| SupportedConeT::SecondOrderConeT(3)));
        let tol = if self.tolerance > 0.0 { self.tolerance } else { 1e-8 };
        let settings = DefaultSettingsBuilder::default()
            .verbose(false)
            .presolve_enable(false)
            .tol_gap_abs(tol)
            .tol_gap_rel(tol)
            .tol_feas(tol)
            // Iterative refinement of every KKT solve costs two thirds of the time on these
            // well-scaled problems and buys nothing at this tolerance.
            .iterative_refinement_enable(false)
            .build()
            .map_err(|e| format!("solver settings: {e}"))?;
        let mut solver =
            DefaultSolver::new(&p, &self.q, &a, &b, &cones, settings).map_err(|e| format!("solver setup: {e}"))?;
        solver.solve();
        match solver.solution.status {
            SolverStatus::Solved | SolverStatus::AlmostSolved => {
                Ok(Some((solver.solution.x.clone(), solver.solution.z.clone())))
            }
            SolverStatus::PrimalInfeasible | SolverStatus::AlmostPrimalInfeasible => Ok(None),
            s => Err(format!("LP/QP solver ended {s:?}")),
        }
    }
}

/// The matrix of `rows` (row `r` the `r`-th), in compressed columns as clarabel's
/// `CscMatrix::new_from_triplets` makes it (rows ascending in each column, repeated entries summed
/// in the order given), by a counting sort: linear in the entries, no comparison sort.
fn csc_of_rows(rows: &[&Row], n: usize) -> CscMatrix<f64> {
    let mut colptr = vec![0usize; n + 1];
    for (row, _) in rows {
        for &(j, _) in row {
            colptr[j + 1] += 1;
        }
    }
    for j in 0..n {
        colptr[j + 1] += colptr[j];
    }
    let nnz = colptr[n];
    let (mut rowval, mut nzval) = (vec![0usize; nnz], vec![0.0; nnz]);
    let mut next = colptr.clone();
    for (r, (row, _)) in rows.iter().enumerate() {
        for &(j, v) in row {
            rowval[next[j]] = r;
            nzval[next[j]] = v;
            next[j] += 1;
        }
    }
    // Sum the entries repeated within a column (adjacent: the rows are visited in order).
    let (mut write, mut start) = (0, 0);
    let mut packed = vec![0usize; n + 1];
    for j in 0..n {
        let end = colptr[j + 1];
        for read in start..end {
            if read > start && rowval[read] == rowval[read - 1] {
                nzval[write - 1] += nzval[read];
            } else {
                rowval[write] = rowval[read];
                nzval[write] = nzval[read];
                write += 1;
            }
        }
        start = end;
        packed[j + 1] = write;
    }
    rowval.truncate(write);
    nzval.truncate(write);
    CscMatrix::new(rows.len(), n, packed, rowval, nzval)
}

#[cfg(test)]
impl Problem {
    /// The same LP solved by microlp (a pure-Rust simplex): the objective value, or the error.
    pub fn solve_microlp(&self) -> Result<f64, String> {
        use microlp::{ComparisonOp, OptimizationDirection, SolveOutcome};
        assert!(self.p_diag.is_empty() && self.p_upper.is_empty() && self.soc.is_empty(), "microlp solves LPs only");
        let mut p = microlp::Problem::new(OptimizationDirection::Minimize);
        let vars: Vec<_> = self.q.iter().map(|c| p.add_var(*c, (f64::NEG_INFINITY, f64::INFINITY))).collect();
        for (rows, op) in [(&self.eq, ComparisonOp::Eq), (&self.le, ComparisonOp::Le)] {
            for (row, b) in rows {
                p.add_constraint(row.iter().map(|&(j, v)| (vars[j], v)).collect::<Vec<_>>(), op, *b);
            }
        }
        match p.solve().map_err(|e| e.to_string())? {
            SolveOutcome::Solution(s) => Ok(s.objective()),
            other => Err(format!("{other:?}")),
        }
    }
    /// Objective `q'x` at `x`.
    pub fn objective(&self, x: &[f64]) -> f64 {
        self.q.iter().zip(x).map(|(q, x)| q * x).sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn small_lp_and_qp() {
        // min -x - y  s.t. x + 2y <= 4, 3x + y <= 6, x, y >= 0  -> x = 1.6, y = 1.2.
        let mut lp = Problem::new(2);
        lp.q = vec![-1.0, -1.0];
        lp.le(vec![(0, 1.0), (1, 2.0)], 4.0);
        lp.le(vec![(0, 3.0), (1, 1.0)], 6.0);
        lp.le(vec![(0, -1.0)], 0.0);
        lp.le(vec![(1, -1.0)], 0.0);
        let x = lp.solve().unwrap();
        assert!((x[0] - 1.6).abs() < 1e-6 && (x[1] - 1.2).abs() < 1e-6, "{x:?}");
        // min x² + y² s.t. x + y = 1 -> (0.5, 0.5).
        let mut qp = Problem::new(2);
        qp.p_diag = vec![2.0, 2.0];
        qp.eq(vec![(0, 1.0), (1, 1.0)], 1.0);
        let x = qp.solve().unwrap();
        assert!((x[0] - 0.5).abs() < 1e-6 && (x[1] - 0.5).abs() < 1e-6, "{x:?}");
    }

    /// The duals against a hand-solved LP: min x + 2y subject to x + y = 1, x <= 0.75, x, y >= 0.
    /// The optimum is (0.75, 0.25); stationarity `q + A'z = 0` gives z = -2 for the equality, 1 for
    /// `x <= 0.75` and 0 for the two bounds that do not bind, in the order the rows were added.
    #[test]
    fn the_duals_satisfy_stationarity() {
        let mut lp = Problem::new(2);
        lp.q = vec![1.0, 2.0];
        lp.eq(vec![(0, 1.0), (1, 1.0)], 1.0);
        lp.le(vec![(0, 1.0)], 0.75);
        lp.le(vec![(0, -1.0)], 0.0);
        lp.le(vec![(1, -1.0)], 0.0);
        let (x, z) = lp.solve_with_duals().unwrap().unwrap();
        assert!((x[0] - 0.75).abs() < 1e-6 && (x[1] - 0.25).abs() < 1e-6, "{x:?}");
        assert_eq!(z.len(), 4);
        assert!((z[0] + 2.0).abs() < 1e-6 && (z[1] - 1.0).abs() < 1e-6, "{z:?}");
        assert!(z[2].abs() < 1e-6 && z[3].abs() < 1e-6, "{z:?}");
    }

    /// A QP whose `P` has entries off its diagonal: min x0² + x0 x1 + 2 x1² - x0 subject to
    /// x0 + x1 = 1 is (1, 0) (on the line the objective is 2 (x0 - 1)²); without the cross term it
    /// would be (5/6, 1/6).
    #[test]
    fn a_qp_with_entries_off_the_diagonal() {
        let mut qp = Problem::new(2);
        qp.p_diag = vec![2.0, 4.0];
        qp.p_upper = vec![(0, 1, 0.5), (0, 1, 0.5)];
        qp.q = vec![-1.0, 0.0];
        qp.eq(vec![(0, 1.0), (1, 1.0)], 1.0);
        let x = qp.solve().unwrap();
        assert!((x[0] - 1.0).abs() < 1e-6 && x[1].abs() < 1e-6, "{x:?}");
    }

    /// The counting-sort assembly gives the very matrix clarabel's own triplet constructor does:
    /// rows ascending in each column, a repeated entry summed, an empty column, an explicit zero kept.
    #[test]
    fn the_rows_matrix_is_clarabels_own() {
        let rows: Vec<Row> = vec![
            (vec![(2, 1.5), (0, -1.0), (2, 0.25)], 0.0),
            (vec![(0, 3.0), (3, 0.0)], 1.0),
            (vec![(3, 2.0), (0, 0.5), (0, 0.125)], 2.0),
        ];
        let refs: Vec<&Row> = rows.iter().collect();
        let ours = csc_of_rows(&refs, 5);
        let (mut ii, mut jj, mut vv) = (Vec::new(), Vec::new(), Vec::new());
        for (r, (row, _)) in rows.iter().enumerate() {
            for &(j, v) in row {
                ii.push(r);
                jj.push(j);
                vv.push(v);
            }
        }
        let theirs = CscMatrix::new_from_triplets(3, 5, ii, jj, vv);
        assert_eq!((ours.m, ours.n), (theirs.m, theirs.n));
        assert_eq!(ours.colptr, theirs.colptr);
        assert_eq!(ours.rowval, theirs.rowval);
        assert_eq!(ours.nzval, theirs.nzval);
        assert_eq!(ours.colptr, vec![0, 3, 3, 4, 6, 6]);
        assert_eq!(ours.nzval, vec![-1.0, 3.0, 0.625, 1.75, 0.0, 2.0]);
    }
}
