//! Multilayer perceptrons in float32 and their blocked evaluation kernel.
//!
//! A model is a chain of dense layers `y = act(W x + b)` with `W` stored row-major as
//! `[output][input]` (PyTorch's `nn.Linear.weight` layout). Evaluation works on tiles of
//! [`TILE`] samples held feature-major (`[feature][sample]`), so that the inner loop over samples
//! maps onto SIMD lanes; eight output units are accumulated at once so that each input lane
//! vector is loaded once per eight fused multiply-adds. The arithmetic of one sample does not
//! depend on its position in a tile or on the other samples, which makes lookup-table values
//! bit-identical to direct evaluation of the same inputs (DESIGN §3 "Scoring modes").

use crate::EmissionError;
use std::sync::Arc;

/// Samples per evaluation tile (one AVX2 register of f32).
pub const TILE: usize = 8;

/// One tile: a value per sample.
pub type Lane = [f32; TILE];

/// Activation applied after a dense layer.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Activation {
    /// No activation (the usual output layer).
    Identity,
    /// Hyperbolic tangent.
    Tanh,
    /// Rectified linear unit `max(0, x)`.
    Relu,
}

impl Activation {
    /// Parse `identity`/`linear`/`none`, `tanh` or `relu`.
    pub fn parse(name: &str) -> Result<Self, EmissionError> {
        match name {
            "identity" | "linear" | "none" => Ok(Self::Identity),
            "tanh" => Ok(Self::Tanh),
            "relu" => Ok(Self::Relu),
            other => Err(EmissionError::Model(format!(
                "unknown activation `{other}`; allowed: `tanh`, `relu`, `identity`"
            ))),
        }
    }
}

/// A dense layer `act(W x + b)`.
#[derive(Clone, Debug)]
pub struct Layer {
    /// Number of inputs.
    pub input_size: usize,
    /// Number of outputs.
    pub output_size: usize,
    /// Row-major `[output][input]` weights.
    pub weight: Vec<f32>,
    /// One bias per output.
    pub bias: Vec<f32>,
    /// Activation after the affine map.
    pub activation: Activation,
}

impl Layer {
    /// Build a layer, checking that the shapes agree and the values are finite.
    pub fn new(
        input_size: usize,
        output_size: usize,
        weight: Vec<f32>,
        bias: Vec<f32>,
        activation: Activation,
    ) -> Result<Self, EmissionError> {
        if input_size == 0 || output_size == 0 {
            return Err(EmissionError::Model(format!(
                "layer of shape `{output_size}x{input_size}` has no units"
            )));
        }
        if weight.len() != input_size * output_size {
            return Err(EmissionError::Model(format!(
                "weight has `{}` values, expected `{output_size}x{input_size}`",
                weight.len()
            )));
        }
        if bias.len() != output_size {
            return Err(EmissionError::Model(format!(
                "bias has `{}` values, expected `{output_size}`",
                bias.len()
            )));
        }
        if weight.iter().chain(&bias).any(|value| !value.is_finite()) {
            return Err(EmissionError::Model(
                "layer holds a non-finite weight or bias".to_string(),
            ));
        }
        Ok(Self {
            input_size,
            output_size,
            weight,
            bias,
            activation,
        })
    }
}

/// A multilayer perceptron with one scalar output.
#[derive(Clone, Debug)]
pub struct Mlp {
    layers: Vec<Layer>,
    /// Each layer's weights transposed to `[input][output]`, the kernel's layout.
    transposed: Vec<Vec<f32>>,
    widest: usize,
}

impl Mlp {
    /// Chain `layers`; each layer's input size must equal the previous output size and the last
    /// layer must have one output.
    pub fn new(layers: Vec<Layer>) -> Result<Self, EmissionError> {
        let Some(last) = layers.last() else {
            return Err(EmissionError::Model(
                "a model needs at least one layer".to_string(),
            ));
        };
        if last.output_size != 1 {
            return Err(EmissionError::Model(format!(
                "the last layer has `{}` outputs; an emission model has exactly 1",
                last.output_size
            )));
        }
        for (index, pair) in layers.windows(2).enumerate() {
            if pair[0].output_size != pair[1].input_size {
                return Err(EmissionError::Model(format!(
                    "layer {index} has `{}` outputs but layer {} takes `{}` inputs",
                    pair[0].output_size,
                    index + 1,
                    pair[1].input_size
                )));
            }
        }
        let widest = layers
            .iter()
            .map(|layer| layer.output_size.max(layer.input_size))
            .max()
            .unwrap_or(1);
        let transposed = layers
            .iter()
            .map(|layer| transpose(&layer.weight, layer.output_size, layer.input_size))
            .collect();
        Ok(Self {
            layers,
            transposed,
            widest,
        })
    }

    /// Number of inputs of the first layer.
    pub fn input_size(&self) -> usize {
        self.layers.first().map_or(0, |layer| layer.input_size)
    }

    /// The layers, first to last.
    pub fn layers(&self) -> &[Layer] {
        &self.layers
    }

    /// Width of the widest layer (sizes the scratch buffers).
    pub fn widest(&self) -> usize {
        self.widest
    }
}

/// `[rows][columns]` → `[columns][rows]`.
fn transpose(values: &[f32], rows: usize, columns: usize) -> Vec<f32> {
    let mut transposed = vec![0.0; values.len()];
    for row in 0..rows {
        for column in 0..columns {
            transposed[column * rows + row] = values[row * columns + column];
        }
    }
    transposed
}

/// A model specialised to one emission condition: the inputs that are constant per condition
/// (temperature, humidity) are folded into the first layer's bias, leaving a first layer over the
/// per-sample inputs only.
#[derive(Clone, Debug)]
pub struct Specialised<'a> {
    mlp: &'a Mlp,
    /// `[sample input][output]` weights of the first layer (shared: specialisations are cached
    /// across calls, see [`Specialised::parts`]).
    first_weight: Arc<[f32]>,
    /// First-layer bias plus the condition inputs' contribution.
    first_bias: Arc<[f32]>,
    sample_inputs: usize,
}

impl<'a> Specialised<'a> {
    /// Specialise `mlp`: `sample_columns[j]` is the first-layer input column fed by per-sample
    /// feature `j`; `constants` are `(column, value)` pairs of condition inputs.
    pub fn new(mlp: &'a Mlp, sample_columns: &[usize], constants: &[(usize, f32)]) -> Self {
        let first = &mlp.layers[0];
        let mut first_weight = Vec::with_capacity(first.output_size * sample_columns.len());
        for &column in sample_columns {
            first_weight.extend(
                (0..first.output_size)
                    .map(|output| first.weight[output * first.input_size + column]),
            );
        }
        let mut first_bias = Vec::with_capacity(first.output_size);
        for output in 0..first.output_size {
            let row = &first.weight[output * first.input_size..(output + 1) * first.input_size];
            // Summed in f64 and rounded once: as close to the exact affine map as f32 allows.
            let folded = constants
                .iter()
                .fold(f64::from(first.bias[output]), |sum, &(column, value)| {
                    sum + f64::from(row[column]) * f64::from(value)
                });
            first_bias.push(folded as f32);
        }
        Self {
            mlp,
            first_weight: first_weight.into(),
            first_bias: first_bias.into(),
            sample_inputs: sample_columns.len(),
        }
    }

    /// The folded first layer (weights, bias), to rebuild this specialisation with
    /// [`Specialised::from_parts`] without folding again.
    pub(crate) fn parts(&self) -> (Arc<[f32]>, Arc<[f32]>) {
        (Arc::clone(&self.first_weight), Arc::clone(&self.first_bias))
    }

    /// A specialisation of `mlp` from the [`Specialised::parts`] of an earlier one of the same
    /// model, sample columns and constants.
    pub(crate) fn from_parts(
        mlp: &'a Mlp,
        (first_weight, first_bias): (Arc<[f32]>, Arc<[f32]>),
    ) -> Self {
        let sample_inputs = first_weight.len() / first_bias.len().max(1);
        Self {
            mlp,
            first_weight,
            first_bias,
            sample_inputs,
        }
    }

    /// Number of per-sample inputs this specialisation takes.
    pub fn sample_inputs(&self) -> usize {
        self.sample_inputs
    }

    /// Evaluate the model on `count` samples: `inputs[j][i]` is per-sample input `j` of sample
    /// `i`; results go to `output[..count]`.
    pub fn evaluate(
        &self,
        inputs: &[&[f32]],
        count: usize,
        output: &mut [f32],
        scratch: &mut Scratch,
    ) {
        kernel::evaluate(self, inputs, count, output, scratch);
    }
}

/// Reusable tile buffers for [`Specialised::evaluate`].
#[derive(Debug, Default)]
pub struct Scratch {
    front: Vec<Lane>,
    back: Vec<Lane>,
    input: Vec<Lane>,
    /// One-sample buffers of the AVX2 kernel.
    front_one: Vec<f32>,
    back_one: Vec<f32>,
}

impl Scratch {
    fn ensure(&mut self, width: usize, inputs: usize) {
        if self.front.len() < width {
            self.front.resize(width, [0.0; TILE]);
            self.back.resize(width, [0.0; TILE]);
        }
        if self.input.len() < inputs {
            self.input.resize(inputs, [0.0; TILE]);
        }
    }
}

/// `tanh` in f32 as a rational function, clamped where `tanh` rounds to ±1 in f32.
///
/// The coefficients are those of Eigen's `generic_fast_tanh_float` (a [13/6] minimax rational
/// approximation); its error is a few ULP, far inside the 1e-5 relative agreement with PyTorch
/// the scoring contract asks for, and unlike libm's `tanhf` it has no branches, so it vectorises.
#[inline(always)]
pub fn tanh_f32(value: f32) -> f32 {
    const CLAMP: f32 = 7.905_311;
    const ALPHA_1: f32 = 4.893_524_6e-3;
    const ALPHA_3: f32 = 6.372_619_3e-4;
    const ALPHA_5: f32 = 1.485_722_4e-5;
    const ALPHA_7: f32 = 5.122_297e-8;
    const ALPHA_9: f32 = -8.604_672e-11;
    const ALPHA_11: f32 = 2.000_188e-13;
    const ALPHA_13: f32 = -2.760_768_5e-16;
    const BETA_0: f32 = 4.893_525e-3;
    const BETA_2: f32 = 2.268_434_6e-3;
    const BETA_4: f32 = 1.185_347_1e-4;
    const BETA_6: f32 = 1.198_258_4e-6;
    let x = value.clamp(-CLAMP, CLAMP);
    let x2 = x * x;
    let mut p = x2 * ALPHA_13 + ALPHA_11;
    p = x2 * p + ALPHA_9;
    p = x2 * p + ALPHA_7;
    p = x2 * p + ALPHA_5;
    p = x2 * p + ALPHA_3;
    p = x2 * p + ALPHA_1;
    p *= x;
    let mut q = x2 * BETA_6 + BETA_4;
    q = x2 * q + BETA_2;
    q = x2 * q + BETA_0;
    p / q
}

mod kernel {
    //! The tiled forward pass: a portable version, and an AVX2 + FMA version (x86-64) chosen at
    //! run time. Both walk the same loops; the AVX2 one holds `BLOCK` = 8 output units of a
    //! tile in eight vector registers.

    use super::{Activation, Lane, Scratch, Specialised};

    /// The loop over tiles and layers, shared by both versions; `$dense` is the layer kernel.
    macro_rules! evaluate_tiles {
        ($dense:ident, $model:expr, $inputs:expr, $count:expr, $output:expr, $scratch:expr) => {{
            let model: &Specialised<'_> = $model;
            let inputs: &[&[f32]] = $inputs;
            let count: usize = $count;
            let output: &mut [f32] = $output;
            let scratch: &mut Scratch = $scratch;
            let layers = model.mlp.layers();
            scratch.ensure(model.mlp.widest(), model.sample_inputs);
            let Scratch {
                front, back, input, ..
            } = scratch;
            let mut start = 0;
            while start < count {
                let width = $crate::mlp::TILE.min(count - start);
                for (lane, column) in input.iter_mut().zip(inputs) {
                    lane[..width].copy_from_slice(&column[start..start + width]);
                    lane[width..].fill(0.0);
                }
                let first = &layers[0];
                $dense(
                    &model.first_weight,
                    &model.first_bias,
                    &input[..model.sample_inputs],
                    &mut front[..first.output_size],
                    first.activation,
                );
                let mut current_width = first.output_size;
                for (layer, transposed) in layers.iter().zip(&model.mlp.transposed).skip(1) {
                    $dense(
                        transposed,
                        &layer.bias,
                        &front[..current_width],
                        &mut back[..layer.output_size],
                        layer.activation,
                    );
                    std::mem::swap(front, back);
                    current_width = layer.output_size;
                }
                output[start..start + width].copy_from_slice(&front[0][..width]);
                start += width;
            }
        }};
    }

    #[inline(always)]
    fn activate(values: &mut Lane, activation: Activation) {
        match activation {
            Activation::Identity => {}
            Activation::Tanh => values
                .iter_mut()
                .for_each(|value| *value = super::tanh_f32(*value)),
            Activation::Relu => values.iter_mut().for_each(|value| *value = value.max(0.0)),
        }
    }

    /// Portable layer kernel: `output[o] = act(bias[o] + sum_i transposed[i][o] * input[i])`.
    fn dense_portable(
        transposed: &[f32],
        bias: &[f32],
        input: &[Lane],
        output: &mut [Lane],
        activation: Activation,
    ) {
        let outputs = bias.len();
        for (unit, target) in output.iter_mut().enumerate().take(outputs) {
            let mut sums = [bias[unit]; super::TILE];
            for (lane, row) in input.iter().zip(transposed.chunks_exact(outputs)) {
                let w = row[unit];
                for (sum, &x) in sums.iter_mut().zip(lane) {
                    *sum += w * x;
                }
            }
            activate(&mut sums, activation);
            *target = sums;
        }
    }

    fn evaluate_portable(
        model: &Specialised<'_>,
        inputs: &[&[f32]],
        count: usize,
        output: &mut [f32],
        scratch: &mut Scratch,
    ) {
        evaluate_tiles!(dense_portable, model, inputs, count, output, scratch);
    }

    #[cfg(target_arch = "x86_64")]
    mod avx2 {
        //! AVX2 + FMA kernel. Only safe intrinsics are used (no raw pointers): lanes convert
        //! to and from `__m256` with `bytemuck::cast`.

        use super::super::{Lane, Scratch, Specialised};
        use super::Activation;
        use std::arch::x86_64::{
            __m256, _mm256_add_ps, _mm256_div_ps, _mm256_fmadd_ps, _mm256_max_ps, _mm256_min_ps,
            _mm256_mul_ps, _mm256_set1_ps, _mm256_setzero_ps,
        };

        /// `tanh` of eight values, the rational function of [`super::super::tanh_f32`].
        #[target_feature(enable = "avx2,fma")]
        fn tanh8(value: __m256) -> __m256 {
            let x = _mm256_max_ps(
                _mm256_min_ps(value, _mm256_set1_ps(7.905_311)),
                _mm256_set1_ps(-7.905_311),
            );
            let x2 = _mm256_mul_ps(x, x);
            let mut p = _mm256_fmadd_ps(
                x2,
                _mm256_set1_ps(-2.760_768_5e-16),
                _mm256_set1_ps(2.000_188e-13),
            );
            p = _mm256_fmadd_ps(x2, p, _mm256_set1_ps(-8.604_672e-11));
            p = _mm256_fmadd_ps(x2, p, _mm256_set1_ps(5.122_297e-8));
            p = _mm256_fmadd_ps(x2, p, _mm256_set1_ps(1.485_722_4e-5));
            p = _mm256_fmadd_ps(x2, p, _mm256_set1_ps(6.372_619_3e-4));
            p = _mm256_fmadd_ps(x2, p, _mm256_set1_ps(4.893_524_6e-3));
            p = _mm256_mul_ps(p, x);
            let mut q = _mm256_fmadd_ps(
                x2,
                _mm256_set1_ps(1.198_258_4e-6),
                _mm256_set1_ps(1.185_347_1e-4),
            );
            q = _mm256_fmadd_ps(x2, q, _mm256_set1_ps(2.268_434_6e-3));
            q = _mm256_fmadd_ps(x2, q, _mm256_set1_ps(4.893_525e-3));
            _mm256_div_ps(p, q)
        }

        #[target_feature(enable = "avx2,fma")]
        fn activate8(value: __m256, activation: Activation) -> __m256 {
            match activation {
                Activation::Identity => value,
                Activation::Tanh => tanh8(value),
                Activation::Relu => _mm256_max_ps(value, _mm256_setzero_ps()),
            }
        }

        /// Layer kernel: eight output units per pass over the inputs, then the remainder (the
        /// 1-output last layer) with four partial sums to break the chain of dependent FMAs.
        #[target_feature(enable = "avx2,fma")]
        fn dense(
            transposed: &[f32],
            bias: &[f32],
            input: &[Lane],
            output: &mut [Lane],
            activation: Activation,
        ) {
            const BLOCK: usize = 8;
            let outputs = bias.len();
            let mut unit = 0;
            while unit + BLOCK <= outputs {
                let mut sums = [_mm256_setzero_ps(); BLOCK];
                for (sum, &value) in sums.iter_mut().zip(&bias[unit..unit + BLOCK]) {
                    *sum = _mm256_set1_ps(value);
                }
                for (lane, row) in input.iter().zip(transposed.chunks_exact(outputs)) {
                    let x: __m256 = bytemuck::cast(*lane);
                    let weights = &row[unit..unit + BLOCK];
                    for (sum, &w) in sums.iter_mut().zip(weights) {
                        *sum = _mm256_fmadd_ps(_mm256_set1_ps(w), x, *sum);
                    }
                }
                for (target, &sum) in output[unit..unit + BLOCK].iter_mut().zip(&sums) {
                    *target = bytemuck::cast(activate8(sum, activation));
                }
                unit += BLOCK;
            }
            while unit < outputs {
                let mut partial = [_mm256_setzero_ps(); 4];
                partial[0] = _mm256_set1_ps(bias[unit]);
                let mut groups = input.chunks_exact(4);
                let mut index = 0;
                for group in groups.by_ref() {
                    for (sum, lane) in partial.iter_mut().zip(group) {
                        let w = _mm256_set1_ps(transposed[index * outputs + unit]);
                        *sum = _mm256_fmadd_ps(w, bytemuck::cast(*lane), *sum);
                        index += 1;
                    }
                }
                for lane in groups.remainder() {
                    let w = _mm256_set1_ps(transposed[index * outputs + unit]);
                    partial[0] = _mm256_fmadd_ps(w, bytemuck::cast(*lane), partial[0]);
                    index += 1;
                }
                let total = _mm256_add_ps(
                    _mm256_add_ps(partial[0], partial[1]),
                    _mm256_add_ps(partial[2], partial[3]),
                );
                output[unit] = bytemuck::cast(activate8(total, activation));
                unit += 1;
            }
        }

        /// [`dense`] for one sample, lanes over output units instead of samples: the same
        /// fused multiply-adds per unit in the same order (and the same remainder partial
        /// sums), so the bits equal `dense`'s for that sample, at an eighth of the work.
        #[target_feature(enable = "avx2,fma")]
        fn dense_one(
            transposed: &[f32],
            bias: &[f32],
            input: &[f32],
            output: &mut [f32],
            activation: Activation,
        ) {
            const BLOCK: usize = 8;
            // Up to GROUP blocks of units at once: independent accumulators hide the FMA
            // latency; each unit still sums its inputs in order.
            const GROUP: usize = 8;
            let outputs = bias.len();
            let mut unit = 0;
            while unit + BLOCK <= outputs {
                let blocks = ((outputs - unit) / BLOCK).min(GROUP);
                let mut lanes = [0.0f32; BLOCK];
                let mut sums = [_mm256_setzero_ps(); GROUP];
                for (block, sum) in sums.iter_mut().enumerate().take(blocks) {
                    let at = unit + block * BLOCK;
                    lanes.copy_from_slice(&bias[at..at + BLOCK]);
                    *sum = bytemuck::cast(lanes);
                }
                for (&x, row) in input.iter().zip(transposed.chunks_exact(outputs)) {
                    let x = _mm256_set1_ps(x);
                    for (block, sum) in sums.iter_mut().enumerate().take(blocks) {
                        let at = unit + block * BLOCK;
                        lanes.copy_from_slice(&row[at..at + BLOCK]);
                        *sum = _mm256_fmadd_ps(bytemuck::cast(lanes), x, *sum);
                    }
                }
                for (block, &sum) in sums.iter().enumerate().take(blocks) {
                    let at = unit + block * BLOCK;
                    let values: [f32; BLOCK] = bytemuck::cast(activate8(sum, activation));
                    output[at..at + BLOCK].copy_from_slice(&values);
                }
                unit += blocks * BLOCK;
            }
            while unit < outputs {
                let mut partial = [0.0f32; 4];
                partial[0] = bias[unit];
                let mut groups = input.chunks_exact(4);
                let mut index = 0;
                for group in groups.by_ref() {
                    for (sum, &x) in partial.iter_mut().zip(group) {
                        *sum = transposed[index * outputs + unit].mul_add(x, *sum);
                        index += 1;
                    }
                }
                for &x in groups.remainder() {
                    partial[0] = transposed[index * outputs + unit].mul_add(x, partial[0]);
                    index += 1;
                }
                let total = (partial[0] + partial[1]) + (partial[2] + partial[3]);
                let values: [f32; BLOCK] =
                    bytemuck::cast(activate8(_mm256_set1_ps(total), activation));
                output[unit] = values[0];
                unit += 1;
            }
        }

        /// Samples one at a time through [`dense_one`] (batches of one or two rows of a
        /// model: per-step rewards).
        #[target_feature(enable = "avx2,fma")]
        fn evaluate_each(
            model: &Specialised<'_>,
            inputs: &[&[f32]],
            count: usize,
            output: &mut [f32],
            scratch: &mut Scratch,
        ) {
            let layers = model.mlp.layers();
            let widest = model.mlp.widest().max(model.sample_inputs);
            scratch.front_one.resize(widest, 0.0);
            scratch.back_one.resize(widest, 0.0);
            let (front, back) = (&mut scratch.front_one, &mut scratch.back_one);
            for (sample, target) in output.iter_mut().enumerate().take(count) {
                for (value, column) in back.iter_mut().zip(inputs) {
                    *value = column[sample];
                }
                let first = &layers[0];
                dense_one(
                    &model.first_weight,
                    &model.first_bias,
                    &back[..model.sample_inputs],
                    &mut front[..first.output_size],
                    first.activation,
                );
                let mut width = first.output_size;
                for (layer, transposed) in layers.iter().zip(&model.mlp.transposed).skip(1) {
                    dense_one(
                        transposed,
                        &layer.bias,
                        &front[..width],
                        &mut back[..layer.output_size],
                        layer.activation,
                    );
                    std::mem::swap(front, back);
                    width = layer.output_size;
                }
                *target = front[0];
            }
        }

        #[target_feature(enable = "avx2,fma")]
        pub(in super::super) fn evaluate(
            model: &Specialised<'_>,
            inputs: &[&[f32]],
            count: usize,
            output: &mut [f32],
            scratch: &mut Scratch,
        ) {
            if count <= 2 {
                evaluate_each(model, inputs, count, output, scratch);
                return;
            }
            evaluate_tiles!(dense, model, inputs, count, output, scratch);
        }
    }

    /// Evaluate with the fastest kernel this CPU runs.
    pub(super) fn evaluate(
        model: &Specialised<'_>,
        inputs: &[&[f32]],
        count: usize,
        output: &mut [f32],
        scratch: &mut Scratch,
    ) {
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx2")
                && std::arch::is_x86_feature_detected!("fma")
            {
                // SAFETY: `avx2::evaluate` needs exactly the AVX2 and FMA features detected here.
                #[allow(unsafe_code)]
                unsafe {
                    avx2::evaluate(model, inputs, count, output, scratch)
                };
                return;
            }
        }
        evaluate_portable(model, inputs, count, output, scratch);
    }

    /// The portable kernel, for tests comparing it with the dispatched one.
    #[cfg(test)]
    pub(super) fn evaluate_reference(
        model: &Specialised<'_>,
        inputs: &[&[f32]],
        count: usize,
        output: &mut [f32],
        scratch: &mut Scratch,
    ) {
        evaluate_portable(model, inputs, count, output, scratch);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tiny_model() -> Mlp {
        // 3 inputs -> 5 tanh -> 1, weights chosen by hand.
        let first = Layer::new(
            3,
            5,
            (0..15).map(|i| (i as f32 - 7.0) * 0.1).collect(),
            vec![0.1, -0.2, 0.3, 0.0, 0.05],
            Activation::Tanh,
        );
        let last = Layer::new(
            5,
            1,
            vec![1.0, -0.5, 0.25, 2.0, -1.0],
            vec![0.7],
            Activation::Identity,
        );
        match (first, last) {
            (Ok(first), Ok(last)) => match Mlp::new(vec![first, last]) {
                Ok(model) => model,
                Err(error) => unreachable!("{error}"),
            },
            _ => unreachable!("valid layers"),
        }
    }

    fn reference(model: &Mlp, input: &[f64]) -> f64 {
        let mut values = input.to_vec();
        for layer in model.layers() {
            let mut next = Vec::with_capacity(layer.output_size);
            for output in 0..layer.output_size {
                let mut sum = f64::from(layer.bias[output]);
                for (column, value) in values.iter().enumerate() {
                    sum += f64::from(layer.weight[output * layer.input_size + column]) * value;
                }
                next.push(match layer.activation {
                    Activation::Identity => sum,
                    Activation::Tanh => sum.tanh(),
                    Activation::Relu => sum.max(0.0),
                });
            }
            values = next;
        }
        values[0]
    }

    #[test]
    fn tanh_approximation_is_within_a_few_ulp() {
        let mut worst = 0.0f64;
        for step in -200_000..=200_000 {
            let x = step as f32 * 5e-5;
            let error = (f64::from(tanh_f32(x)) - f64::from(x).tanh()).abs();
            worst = worst.max(error / f64::from(x).tanh().abs().max(1e-30));
        }
        assert!(worst < 2e-6, "worst relative error {worst}");
        assert_eq!(tanh_f32(100.0), 1.0);
        assert_eq!(tanh_f32(-100.0), -1.0);
    }

    #[test]
    fn forward_matches_f64_reference_and_is_position_independent() {
        let model = tiny_model();
        let specialised = Specialised::new(&model, &[0, 1, 2], &[]);
        let count = 37;
        let columns: Vec<Vec<f32>> = (0..3)
            .map(|feature| {
                (0..count)
                    .map(|i| ((i * 7 + feature * 3) % 11) as f32 * 0.3 - 1.5)
                    .collect()
            })
            .collect();
        let views: Vec<&[f32]> = columns.iter().map(Vec::as_slice).collect();
        let mut output = vec![0.0; count];
        let mut scratch = Scratch::default();
        specialised.evaluate(&views, count, &mut output, &mut scratch);
        let mut portable = vec![0.0; count];
        kernel::evaluate_reference(&specialised, &views, count, &mut portable, &mut scratch);
        for i in 0..count {
            let input: Vec<f64> = columns.iter().map(|column| f64::from(column[i])).collect();
            let expected = reference(&model, &input);
            assert!((f64::from(output[i]) - expected).abs() <= 1e-5 * expected.abs().max(1.0));
            assert!((output[i] - portable[i]).abs() <= 1e-5 * portable[i].abs().max(1.0));
            // The same sample alone in a tile gives the same bits.
            let single: Vec<Vec<f32>> = columns.iter().map(|column| vec![column[i]]).collect();
            let single_views: Vec<&[f32]> = single.iter().map(Vec::as_slice).collect();
            let mut one = [0.0f32];
            specialised.evaluate(&single_views, 1, &mut one, &mut scratch);
            assert_eq!(one[0].to_bits(), output[i].to_bits());
        }
    }

    #[test]
    fn one_sample_kernel_gives_the_tile_kernel_bits() -> Result<(), EmissionError> {
        // Wide enough for the 8-unit blocks and a remainder unit in a hidden layer, with a
        // condition input folded into the first layer, as the suites run.
        let sizes = [(5, 16), (16, 9), (9, 1)];
        let mut layers = Vec::new();
        for (number, &(inputs, outputs)) in sizes.iter().enumerate() {
            let weight = (0..inputs * outputs)
                .map(|i| ((i * 37 + number * 11) % 23) as f32 * 0.07 - 0.8)
                .collect();
            let bias = (0..outputs).map(|i| (i % 5) as f32 * 0.1 - 0.2).collect();
            let activation = if number + 1 == sizes.len() {
                Activation::Identity
            } else {
                Activation::Tanh
            };
            layers.push(Layer::new(inputs, outputs, weight, bias, activation)?);
        }
        let model = Mlp::new(layers)?;
        let specialised = Specialised::new(&model, &[2, 3, 4], &[(0, 21.0), (1, 55.0)]);
        let count = 19;
        let columns: Vec<Vec<f32>> = (0..3)
            .map(|feature| {
                (0..count)
                    .map(|i| ((i * 5 + feature * 7) % 13) as f32 * 0.9 - 4.0)
                    .collect()
            })
            .collect();
        let views: Vec<&[f32]> = columns.iter().map(Vec::as_slice).collect();
        let mut tiled = vec![0.0; count];
        let mut scratch = Scratch::default();
        specialised.evaluate(&views, count, &mut tiled, &mut scratch);
        for start in (0..count).step_by(2) {
            let width = 2.min(count - start);
            let part: Vec<&[f32]> = columns
                .iter()
                .map(|column| &column[start..start + width])
                .collect();
            let mut each = [0.0f32; 2];
            specialised.evaluate(&part, width, &mut each, &mut scratch);
            for offset in 0..width {
                assert_eq!(each[offset].to_bits(), tiled[start + offset].to_bits());
            }
        }
        Ok(())
    }

    #[test]
    fn condition_inputs_fold_into_the_bias() {
        let model = tiny_model();
        let folded = Specialised::new(&model, &[1, 2], &[(0, 0.8)]);
        let columns = [vec![0.5f32, -0.25], vec![1.5f32, 0.0]];
        let views: Vec<&[f32]> = columns.iter().map(Vec::as_slice).collect();
        let mut output = vec![0.0; 2];
        folded.evaluate(&views, 2, &mut output, &mut Scratch::default());
        for i in 0..2 {
            let expected = reference(
                &model,
                &[0.8, f64::from(columns[0][i]), f64::from(columns[1][i])],
            );
            assert!((f64::from(output[i]) - expected).abs() <= 1e-5 * expected.abs().max(1.0));
        }
    }

    #[test]
    fn bad_shapes_are_model_errors() {
        assert!(Layer::new(3, 2, vec![0.0; 5], vec![0.0; 2], Activation::Tanh).is_err());
        assert!(Layer::new(3, 2, vec![0.0; 6], vec![0.0; 3], Activation::Tanh).is_err());
        assert!(Layer::new(1, 1, vec![f32::NAN], vec![0.0], Activation::Tanh).is_err());
        assert!(Mlp::new(vec![]).is_err());
        assert!(Activation::parse("sigmoid").is_err());
    }
}
