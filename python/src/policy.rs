//! Policies for Python: fmrl's `.fmrlpol` files, networks built from arrays (a policy trained
//! elsewhere), the greedy forward pass, and ONNX export.

use std::path::PathBuf;

use numpy::ndarray::{Array1, Array2};
use numpy::{PyArray1, PyArray2, PyReadonlyArray1, PyReadonlyArray2, ToPyArray};
use pyo3::prelude::*;

use fmrl_core::certify::cert::policy_hash;
use fmrl_core::export::onnx::{to_onnx, Batch};
use fmrl_core::policy::{BatchScratch, Dense, Mlp, Policy as CorePolicy};
use fmrl_core::pong::{Action, NUM_ACTIONS, OBS_DIM};

use crate::{config_from_json, os_error, value_error};

/// A policy network: observations `(n, 5)` to logits `(n, 3)`, acting by argmax (ties to the
/// lowest index), exactly as fmrl's nodes and commands run it.
#[pyclass(name = "Policy", module = "fmrl._fmrl")]
#[derive(Clone)]
pub struct Policy {
    pub inner: CorePolicy,
}

/// The rows of `obs` as fixed-size observations, refusing a wrong width or a non-finite value.
fn observation_rows(obs: &PyReadonlyArray2<'_, f32>) -> PyResult<Vec<[f32; OBS_DIM]>> {
    let view = obs.as_array();
    if view.ncols() != OBS_DIM {
        return Err(value_error(format!(
            "observations have {} columns: a Pong observation has {OBS_DIM} (ball x, y, vx, vy, paddle x)",
            view.ncols()
        )));
    }
    let mut rows = Vec::with_capacity(view.nrows());
    for (i, row) in view.rows().into_iter().enumerate() {
        let mut o = [0.0; OBS_DIM];
        for (slot, &v) in o.iter_mut().zip(row.iter()) {
            if !v.is_finite() {
                return Err(value_error(format!(
                    "observation {i} holds {v}: every value must be finite"
                )));
            }
            *slot = v;
        }
        rows.push(o);
    }
    Ok(rows)
}

#[pymethods]
impl Policy {
    /// Reads a `.fmrlpol` file.
    #[staticmethod]
    fn load(path: PathBuf) -> PyResult<Policy> {
        let inner = CorePolicy::load(&path).map_err(|e| os_error(&path, e))?;
        Ok(Policy { inner })
    }

    /// Writes the policy as a `.fmrlpol` file.
    fn save(&self, path: PathBuf) -> PyResult<()> {
        self.inner.save(&path).map_err(|e| os_error(&path, e))
    }

    /// A randomly initialised policy with hidden widths `hidden`, normalising observations for
    /// the game `config` (JSON), from `seed`.
    #[staticmethod]
    fn random(hidden: Vec<usize>, seed: u64, config: &str) -> PyResult<Policy> {
        let config = config_from_json(config)?;
        let inner = CorePolicy::new_random(&config, &hidden, seed).map_err(value_error)?;
        Ok(Policy { inner })
    }

    /// A policy from its parts: per layer the weights `(outputs, inputs)` and the bias, with
    /// ReLU between layers and none after the last; inputs are first normalised as
    /// `(obs - input_offset) * input_scale`. Shapes must chain from 5 inputs to 3 logits.
    #[staticmethod]
    fn from_layers(
        weights: Vec<PyReadonlyArray2<'_, f32>>,
        biases: Vec<PyReadonlyArray1<'_, f32>>,
        input_offset: Vec<f32>,
        input_scale: Vec<f32>,
    ) -> PyResult<Policy> {
        if weights.len() != biases.len() {
            return Err(value_error(format!(
                "{} weight matrices and {} biases: give one bias per layer",
                weights.len(),
                biases.len()
            )));
        }
        let layers = weights
            .iter()
            .zip(&biases)
            .map(|(w, b)| Dense { weights: w.as_array().to_owned(), bias: b.as_array().to_owned() })
            .collect();
        let net = Mlp::from_parts(layers, input_offset, input_scale).map_err(value_error)?;
        let inner = CorePolicy::from_net(net).map_err(value_error)?;
        Ok(Policy { inner })
    }

    /// Per layer `(weights, bias)`: weights `(outputs, inputs)`.
    #[allow(clippy::type_complexity)]
    fn layers<'py>(
        &self,
        py: Python<'py>,
    ) -> Vec<(Bound<'py, PyArray2<f32>>, Bound<'py, PyArray1<f32>>)> {
        self.inner
            .net
            .layers()
            .iter()
            .map(|l| (l.weights.to_pyarray(py), l.bias.to_pyarray(py)))
            .collect()
    }

    /// The input normalisation's offsets (subtracted first).
    #[getter]
    fn input_offset(&self) -> Vec<f32> {
        self.inner.net.input_offset().to_vec()
    }

    /// The input normalisation's scales (multiplied after the offset).
    #[getter]
    fn input_scale(&self) -> Vec<f32> {
        self.inner.net.input_scale().to_vec()
    }

    /// `[inputs, hidden.., outputs]`.
    #[getter]
    fn layer_sizes(&self) -> Vec<usize> {
        self.inner.net.layer_sizes()
    }

    /// The policy version recorded with it (the pipeline counts its updates).
    #[getter]
    fn version(&self) -> u64 {
        self.inner.version
    }

    /// SHA-256 of the network's shape and parameters: the hash a certificate names.
    #[getter]
    fn sha256(&self) -> String {
        policy_hash(&self.inner)
    }

    /// Logits `(n, 3)` of observations `(n, 5)`, by fmrl's batched kernel.
    fn logits<'py>(
        &self,
        py: Python<'py>,
        obs: PyReadonlyArray2<'py, f32>,
    ) -> PyResult<Bound<'py, PyArray2<f32>>> {
        let rows = observation_rows(&obs)?;
        let mut out = vec![0.0; rows.len() * NUM_ACTIONS];
        self.inner.net.forward_rows(rows.as_flattened(), &mut BatchScratch::default(), &mut out);
        let logits = Array2::from_shape_vec((rows.len(), NUM_ACTIONS), out).map_err(value_error)?;
        Ok(PyArray2::from_owned_array(py, logits))
    }

    /// Greedy actions `(n,)` (0 left, 1 stay, 2 right) of observations `(n, 5)`.
    fn act<'py>(
        &self,
        py: Python<'py>,
        obs: PyReadonlyArray2<'py, f32>,
    ) -> PyResult<Bound<'py, PyArray1<i64>>> {
        let rows = observation_rows(&obs)?;
        let (mut logits, mut actions) = (Vec::new(), Vec::new());
        self.inner.act_rows(&rows, &mut BatchScratch::default(), &mut logits, &mut actions);
        let indices: Array1<i64> = actions.iter().map(|a: &Action| a.index() as i64).collect();
        Ok(PyArray1::from_owned_array(py, indices))
    }

    /// Writes the policy as an ONNX model (`Sub`, `Mul`, then `Gemm`/`Relu` per layer; input
    /// `obs` `[batch, 5]`, output `logits` `[batch, 3]`). `fixed_batch` writes the batch-1 form
    /// VNN-COMP tools parse.
    #[pyo3(signature = (path, fixed_batch = false))]
    fn to_onnx(&self, path: PathBuf, fixed_batch: bool) -> PyResult<()> {
        let rows = if fixed_batch { Batch::One } else { Batch::Any };
        std::fs::write(&path, to_onnx(&self.inner, rows)).map_err(|e| os_error(&path, e))
    }

    fn __repr__(&self) -> String {
        format!(
            "fmrl.Policy(layer_sizes={:?}, version={})",
            self.inner.net.layer_sizes(),
            self.inner.version
        )
    }

    /// Number of weights and biases.
    #[getter]
    fn parameter_count(&self) -> usize {
        self.inner.net.parameter_count()
    }
}
