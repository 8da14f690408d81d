//! The factorised system `L + εI` of a texel graph (supernodal Cholesky from `faer`).

use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::cholesky::llt::factor::LltRegularization;
use faer::sparse::linalg::cholesky::{
    LltRef, SymbolicCholesky, SymmetricOrdering, factorize_symbolic_cholesky,
};
use faer::sparse::{SparseColMatRef, SymbolicSparseColMatRef};
use faer::{Conj, MatMut, Par, Side};

use crate::error::{Result, TexError};
use crate::texel_graph::TexelGraph;

/// A factorised `L + εI`.
pub(super) struct Factor {
    /// Number of unknowns.
    pub(super) n: usize,
    symbolic: SymbolicCholesky<u32>,
    pub(super) values: Vec<f64>,
    /// The same factor rounded to `f32`, for the per-frame solves: the triangular solves are
    /// bound by reading the factor, so half the bytes is about half the time. The system's
    /// condition number is at most `(2·deg_max + ε)/ε` (≈ 10³ for the default coarse `ε`),
    /// so a single-precision solve keeps a correction to about 10⁻⁴ of its size — far below
    /// the 8-bit quantisation of a written texture.
    values32: Vec<f32>,
}

pub(super) fn factor_error(unknowns: usize, e: impl std::fmt::Debug) -> TexError {
    TexError::Factorisation {
        unknowns,
        message: format!("{e:?}"),
    }
}

fn parallelism() -> Par {
    #[cfg(feature = "rayon")]
    {
        Par::rayon(0)
    }
    #[cfg(not(feature = "rayon"))]
    {
        Par::Seq
    }
}

impl Factor {
    pub(super) fn new(graph: &TexelGraph, epsilon: f64) -> Result<Factor> {
        let n = graph.num_nodes();
        if n == 0 {
            return Err(TexError::InvalidParameter {
                name: "texel map",
                message: "no texel lies in a chart: check the mesh's UVs and the texture size"
                    .into(),
            });
        }
        // Upper triangle in CSC: column j holds its neighbours i < j (ascending), then (j, j).
        let mut col_ptr = Vec::with_capacity(n + 1);
        let mut row_idx = Vec::with_capacity(graph.links.len() + n);
        let mut vals = Vec::with_capacity(graph.links.len() + n);
        col_ptr.push(0u32);
        for j in 0..n {
            let nb = graph.neighbours(j);
            for &i in nb.iter().filter(|&&i| (i as usize) < j) {
                row_idx.push(i);
                vals.push(-1.0f64);
            }
            row_idx.push(j as u32);
            vals.push(nb.len() as f64 + epsilon);
            col_ptr.push(row_idx.len() as u32);
        }
        let sym = SymbolicSparseColMatRef::new_checked(n, n, &col_ptr, None, &row_idx);
        let a = SparseColMatRef::new(sym, &vals);
        let symbolic = factorize_symbolic_cholesky(
            sym,
            Side::Upper,
            SymmetricOrdering::Amd,
            Default::default(),
        )
        .map_err(|e| factor_error(n, e))?;
        let mut values = Vec::new();
        values
            .try_reserve_exact(symbolic.len_val())
            .map_err(|e| factor_error(n, e))?;
        values.resize(symbolic.len_val(), 0.0f64);
        let par = parallelism();
        let mut mem = MemBuffer::try_new(
            symbolic.factorize_numeric_llt_scratch::<f64>(par, Default::default()),
        )
        .map_err(|e| factor_error(n, e))?;
        symbolic
            .factorize_numeric_llt(
                &mut values,
                a,
                Side::Upper,
                LltRegularization::default(),
                par,
                MemStack::new(&mut mem),
                Default::default(),
            )
            .map_err(|e| factor_error(n, e))?;
        let values32 = values.iter().map(|&v| v as f32).collect();
        Ok(Factor {
            n,
            symbolic,
            values,
            values32,
        })
    }

    /// Workspace of a solve of `columns` right-hand sides at once (in `f64`, which also
    /// serves the `f32` solve).
    pub(super) fn scratch(&self, columns: usize) -> Result<MemBuffer> {
        MemBuffer::try_new(
            self.symbolic
                .solve_in_place_scratch::<f64>(columns.max(1), Par::Seq),
        )
        .map_err(|e| factor_error(self.n, e))
    }

    /// Solves `(L + εI) X = B` in place for the columns of `x` (column-major, `n` rows, `x`
    /// holds `B` on entry), serially. Several columns in one call read the factor once: the
    /// triangular solves are bound by reading the factor, not by arithmetic.
    ///
    /// `mem` must come from [`Factor::scratch`] with at least as many columns.
    pub(super) fn solve(&self, x: &mut [f64], mem: &mut MemBuffer) {
        self.solve_with(&self.values, x, mem);
    }

    /// [`Factor::solve`] in single precision, with the factor rounded to `f32` (see the field
    /// `values32`).
    pub(super) fn solve32(&self, x: &mut [f32], mem: &mut MemBuffer) {
        self.solve_with(&self.values32, x, mem);
    }

    /// The two triangular solves with the factor's structure and `values` of either precision.
    fn solve_with<T: faer::traits::ComplexField>(
        &self,
        values: &[T],
        x: &mut [T],
        mem: &mut MemBuffer,
    ) {
        debug_assert!(self.n > 0 && x.len() % self.n == 0);
        let columns = x.len() / self.n;
        LltRef::new(&self.symbolic, values).solve_in_place_with_conj(
            Conj::No,
            MatMut::from_column_major_slice_mut(x, self.n, columns),
            Par::Seq,
            MemStack::new(mem),
        );
    }
}
