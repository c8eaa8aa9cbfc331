//! Emission model suites: a set of MLPs sharing one input layout, with idle floors and the
//! binning that defines `lut` mode (DESIGN §3 "Emission model suites").
//!
//! Inputs come from two places: *sample* features vary per trajectory row (speed, acceleration,
//! grade) and *condition* features are constant per emission condition (temperature,
//! humidity). Each model input names one of them, so suites with different input orders
//! (neuralmoves puts the climate first, IntersectionZoo last) share one engine.

use crate::lut::LutCache;
use crate::mlp::{Mlp, Scratch, Specialised};
use crate::EmissionError;
use std::collections::HashMap;
use std::sync::{Arc, Mutex, RwLock};

/// Where a model input comes from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum InputSource {
    /// Per-sample feature number `j`.
    Sample(usize),
    /// Per-condition feature number `j`.
    Condition(usize),
}

/// A named input feature.
#[derive(Clone, Debug)]
pub struct Feature {
    /// Column name used in error messages (`speed`, `temperature`, ...).
    pub name: String,
    /// Whether negative values are invalid (speed).
    pub nonnegative: bool,
    /// Bin width of `lut` mode in the feature's unit; values are rounded half-to-even to a
    /// multiple of it.
    pub bin: f64,
}

/// The layout shared by every model of a suite.
#[derive(Clone, Debug)]
pub struct Layout {
    /// Per-sample features; the first two are the axes of the lookup tables.
    pub sample_features: Vec<Feature>,
    /// Per-condition features.
    pub condition_features: Vec<Feature>,
    /// The source of each model input, in the models' input order.
    pub inputs: Vec<InputSource>,
}

/// Most table-key slots: the model plus the binned non-axis features.
pub(crate) const KEY_SLOTS: usize = 8;

impl Layout {
    fn validate(&self) -> Result<(), EmissionError> {
        let samples = self.sample_features.len();
        let conditions = self.condition_features.len();
        if samples < 2 {
            return Err(EmissionError::Config(format!(
                "a suite needs at least 2 per-sample features (speed, acceleration), got `{samples}`"
            )));
        }
        if samples - 2 + conditions + 1 > KEY_SLOTS {
            return Err(EmissionError::Config(format!(
                "a suite takes at most `{}` features besides speed and acceleration",
                KEY_SLOTS - 1
            )));
        }
        for feature in self.sample_features.iter().chain(&self.condition_features) {
            if !(feature.bin.is_finite() && feature.bin > 0.0) {
                return Err(EmissionError::Config(format!(
                    "the `lut` bin of `{}` must be a positive number, got `{}`",
                    feature.name, feature.bin
                )));
            }
        }
        let mut seen_samples = vec![0usize; samples];
        let mut seen_conditions = vec![0usize; conditions];
        for source in &self.inputs {
            match *source {
                InputSource::Sample(j) if j < samples => seen_samples[j] += 1,
                InputSource::Condition(j) if j < conditions => seen_conditions[j] += 1,
                other => {
                    return Err(EmissionError::Config(format!(
                        "model input `{other:?}` names no declared feature"
                    )))
                }
            }
        }
        if seen_samples
            .iter()
            .chain(&seen_conditions)
            .any(|&count| count != 1)
        {
            return Err(EmissionError::Config(
                "each declared feature must feed exactly one model input".to_string(),
            ));
        }
        Ok(())
    }

    /// Model input column of each per-sample feature.
    pub(crate) fn sample_columns(&self) -> Vec<usize> {
        let mut columns = vec![0; self.sample_features.len()];
        for (column, source) in self.inputs.iter().enumerate() {
            if let InputSource::Sample(j) = *source {
                columns[j] = column;
            }
        }
        columns
    }

    /// `(model input column, value)` of each condition feature for one condition.
    pub(crate) fn condition_constants(&self, condition: &[f32]) -> Vec<(usize, f32)> {
        self.inputs
            .iter()
            .enumerate()
            .filter_map(|(column, source)| match *source {
                InputSource::Condition(j) => Some((column, condition[j])),
                InputSource::Sample(_) => None,
            })
            .collect()
    }
}

/// A loaded suite: models, idle floors, layout and the lookup-table cache of `lut` mode.
#[derive(Debug)]
pub struct Suite {
    pub(crate) models: Vec<Mlp>,
    pub(crate) floors: Vec<f32>,
    pub(crate) layout: Layout,
    pub(crate) sample_columns: Vec<usize>,
    pub(crate) lut: RwLock<LutCache>,
    /// Folded first layers by (model, condition values' bits), kept across calls: a per-step
    /// call scores a few rows of many models under the same condition again and again.
    pub(crate) folded: Mutex<HashMap<(usize, Vec<u32>), FoldedLayer>>,
}

/// [`Specialised::parts`]: first-layer weights and bias.
pub(crate) type FoldedLayer = (Arc<[f32]>, Arc<[f32]>);

/// Most folded first layers kept (beyond, the cache is emptied).
const MAX_FOLDED: usize = 1 << 14;

impl Suite {
    /// Build a suite. Every model must take `layout.inputs.len()` inputs; `floors[m]` is model
    /// `m`'s idle floor in g/s (finite, ≥ 0).
    pub fn new(models: Vec<Mlp>, floors: Vec<f32>, layout: Layout) -> Result<Self, EmissionError> {
        layout.validate()?;
        if models.is_empty() {
            return Err(EmissionError::Model(
                "a suite needs at least one model".to_string(),
            ));
        }
        if floors.len() != models.len() {
            return Err(EmissionError::Model(format!(
                "`{}` idle floors for `{}` models",
                floors.len(),
                models.len()
            )));
        }
        for (index, model) in models.iter().enumerate() {
            if model.input_size() != layout.inputs.len() {
                return Err(EmissionError::Model(format!(
                    "model {index} takes `{}` inputs, the suite declares `{}`",
                    model.input_size(),
                    layout.inputs.len()
                )));
            }
        }
        if let Some(index) = floors
            .iter()
            .position(|floor| !(floor.is_finite() && *floor >= 0.0))
        {
            return Err(EmissionError::Model(format!(
                "idle floor of model {index} is `{}`; it must be finite and ≥ 0",
                floors[index]
            )));
        }
        let sample_columns = layout.sample_columns();
        Ok(Self {
            models,
            floors,
            layout,
            sample_columns,
            lut: RwLock::new(LutCache::default()),
            folded: Mutex::new(HashMap::new()),
        })
    }

    /// Number of models.
    pub fn len(&self) -> usize {
        self.models.len()
    }

    /// Whether the suite has no models (never true for a built suite).
    pub fn is_empty(&self) -> bool {
        self.models.is_empty()
    }

    /// The shared input layout.
    pub fn layout(&self) -> &Layout {
        &self.layout
    }

    /// Idle floors in g/s, one per model.
    pub fn floors(&self) -> &[f32] {
        &self.floors
    }

    /// Raw output (g/s, no floor) of model `model` on inputs in the model's own input order:
    /// `inputs[j][i]` is input `j` of sample `i`. For tests against other implementations.
    pub fn forward(&self, model: usize, inputs: &[&[f32]]) -> Result<Vec<f32>, EmissionError> {
        let Some(mlp) = self.models.get(model) else {
            return Err(EmissionError::Data(format!(
                "model index `{model}` is outside `0..{}`",
                self.models.len()
            )));
        };
        if inputs.len() != mlp.input_size() {
            return Err(EmissionError::Data(format!(
                "`{}` input columns given, the model takes `{}`",
                inputs.len(),
                mlp.input_size()
            )));
        }
        let count = inputs.first().map_or(0, |column| column.len());
        if inputs.iter().any(|column| column.len() != count) {
            return Err(EmissionError::Data(
                "input columns differ in length".to_string(),
            ));
        }
        let columns: Vec<usize> = (0..mlp.input_size()).collect();
        let specialised = Specialised::new(mlp, &columns, &[]);
        let mut output = vec![0.0f32; count];
        specialised.evaluate(inputs, count, &mut output, &mut Scratch::default());
        Ok(output)
    }

    /// Model `model` specialised to the condition values `values` (in the suite's condition
    /// feature order), folded once and then served from the cache.
    pub(crate) fn specialise(&self, model: usize, values: &[f32]) -> Specialised<'_> {
        let key = (
            model,
            values
                .iter()
                .map(|value| value.to_bits())
                .collect::<Vec<_>>(),
        );
        if let Ok(cache) = self.folded.lock() {
            if let Some(parts) = cache.get(&key) {
                return Specialised::from_parts(&self.models[model], parts.clone());
            }
        }
        let specialised = Specialised::new(
            &self.models[model],
            &self.sample_columns,
            &self.layout.condition_constants(values),
        );
        if let Ok(mut cache) = self.folded.lock() {
            if cache.len() >= MAX_FOLDED {
                cache.clear();
            }
            cache.insert(key, specialised.parts());
        }
        specialised
    }

    /// Number of lookup-table values cached by `lut` mode so far.
    pub fn lut_cached_values(&self) -> usize {
        self.lut.read().map_or(0, |cache| cache.cached_values())
    }

    /// Drop every cached lookup-table value.
    pub fn clear_lut(&self) {
        if let Ok(mut cache) = self.lut.write() {
            *cache = LutCache::default();
        }
    }
}
