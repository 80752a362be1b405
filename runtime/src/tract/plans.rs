//! tract plans specialised to concrete axis sizes.
//!
//! The graphs leave `batch` and the sequence axes symbolic. tract optimises a graph far better
//! when those sizes are known: it folds the shape arithmetic, picks matmul kernels for the real
//! sizes and packs operands once (several times faster per call on these graphs; the figures
//! are in `bench/RESULTS.md`). So each graph keeps its decluttered symbolic model and makes one
//! optimised plan per set of axis sizes it meets (batch 1 at load, the rest on first use), each
//! with its own pool of states.
//!
//! Every call with the same sizes runs the same plan, so answers do not depend on what ran
//! before. The plans held per graph are bounded by bytes of weights (least recently used
//! dropped first); a dropped plan is rebuilt identically when its sizes come back.

use crate::error::RuntimeError;
use crate::pool::{Pool, PoolGuard};
use std::collections::HashMap;
use std::sync::{Arc, Mutex};
use tract_onnx::prelude::*;

pub type Plan = Arc<TypedRunnableModel>;
pub type State = TypedSimpleState;

/// The weight bytes of specialised plans one graph may hold (each plan packs its own copy).
const PLAN_BYTES_BUDGET: usize = 512 << 20;
/// At least this many plans per graph whatever their size (a step graph needs one per past
/// length of a plan).
const MIN_PLANS: usize = 16;

/// One optimised plan, held by the states that run it.
pub struct Specialised {
    states: Pool<State, RuntimeError>,
}

impl Specialised {
    pub fn state(&self) -> Result<PoolGuard<'_, State, RuntimeError>, RuntimeError> {
        self.states.take()
    }
}

/// Where a symbol's value is read: input `input`, axis `axis`.
#[derive(Debug, Clone)]
struct SymbolAxis {
    symbol: Symbol,
    input: usize,
    axis: usize,
}

struct Cache {
    plans: HashMap<Vec<usize>, (Arc<Specialised>, u64)>,
    tick: u64,
}

/// A graph's symbolic model and its specialised plans.
pub struct SpecialisedPlans {
    name: &'static str,
    model: TypedModel,
    /// Each distinct symbol of the inputs once, in order of first appearance.
    symbols: Vec<SymbolAxis>,
    /// Every input axis that is a plain symbol (to check that inputs agree on its size).
    axes: Vec<SymbolAxis>,
    max_plans: usize,
    /// States made with each plan (more are made when more calls run it at once).
    prepared: usize,
    cache: Mutex<Cache>,
}

fn weight_bytes(model: &TypedModel) -> usize {
    model
        .nodes()
        .iter()
        .filter_map(|n| n.op_as::<tract_onnx::tract_core::ops::konst::Const>())
        .map(|c| c.val().len() * c.val().datum_type().size_of())
        .sum()
}

impl SpecialisedPlans {
    /// `model` is the graph typed and decluttered, its axes still symbolic; each plan is made
    /// with `prepared` states.
    pub fn new(name: &'static str, model: TypedModel, prepared: usize) -> Result<SpecialisedPlans, RuntimeError> {
        let err = |e: TractError| RuntimeError::new(name, format!("{e:#}"));
        let mut axes = Vec::new();
        for (input, outlet) in model.input_outlets().map_err(err)?.iter().enumerate() {
            let fact = model.outlet_fact(*outlet).map_err(err)?;
            for (axis, dim) in fact.shape.iter().enumerate() {
                if let TDim::Sym(symbol) = dim {
                    axes.push(SymbolAxis {
                        symbol: symbol.clone(),
                        input,
                        axis,
                    });
                }
            }
        }
        let mut symbols: Vec<SymbolAxis> = Vec::new();
        for a in &axes {
            if !symbols.iter().any(|s| s.symbol == a.symbol) {
                symbols.push(a.clone());
            }
        }
        let bytes = weight_bytes(&model).max(1);
        Ok(SpecialisedPlans {
            name,
            max_plans: (PLAN_BYTES_BUDGET / bytes).max(MIN_PLANS),
            prepared: prepared.max(1),
            model,
            symbols,
            axes,
            cache: Mutex::new(Cache {
                plans: HashMap::new(),
                tick: 0,
            }),
        })
    }

    /// The sizes of the symbolic axes for inputs of these shapes (in the graph's input order).
    pub fn sizes_of(&self, shapes: &[&[usize]]) -> Result<Vec<usize>, RuntimeError> {
        let size = |a: &SymbolAxis| {
            shapes.get(a.input).and_then(|s| s.get(a.axis)).copied().ok_or_else(|| {
                RuntimeError::new(
                    self.name,
                    format!("input {} has no axis {} (the graph's {})", a.input, a.axis, a.symbol),
                )
            })
        };
        let sizes = self.symbols.iter().map(size).collect::<Result<Vec<_>, _>>()?;
        for a in &self.axes {
            let k = self.symbols.iter().position(|s| s.symbol == a.symbol).unwrap_or(0);
            let got = size(a)?;
            if got != sizes[k] {
                return Err(RuntimeError::new(
                    self.name,
                    format!(
                        "inputs disagree on {}: input {} axis {} is {got}, input {} axis {} is {}",
                        a.symbol, a.input, a.axis, self.symbols[k].input, self.symbols[k].axis, sizes[k]
                    ),
                ));
            }
        }
        Ok(sizes)
    }

    /// The plan for these axis sizes, made now if it is not held.
    pub fn get(&self, sizes: &[usize]) -> Result<Arc<Specialised>, RuntimeError> {
        let mut cache = self.cache.lock().unwrap_or_else(|p| p.into_inner());
        cache.tick += 1;
        let tick = cache.tick;
        if let Some((plan, used)) = cache.plans.get_mut(sizes) {
            *used = tick;
            return Ok(plan.clone());
        }
        // Made under the lock: two calls needing the same new sizes make it once. Making one
        // takes tens of milliseconds on the small model, and happens once per new size.
        let made = Arc::new(self.make(sizes)?);
        if cache.plans.len() >= self.max_plans {
            if let Some(oldest) = cache
                .plans
                .iter()
                .min_by_key(|(_, (_, used))| *used)
                .map(|(k, _)| k.clone())
            {
                cache.plans.remove(&oldest);
            }
        }
        cache.plans.insert(sizes.to_vec(), (made.clone(), tick));
        Ok(made)
    }

    /// How many specialised plans the graph holds at most.
    pub fn capacity(&self) -> usize {
        self.max_plans
    }

    /// How many specialised plans are held now.
    #[cfg(test)]
    pub fn held(&self) -> usize {
        self.cache.lock().unwrap_or_else(|p| p.into_inner()).plans.len()
    }

    fn make(&self, sizes: &[usize]) -> Result<Specialised, RuntimeError> {
        let name = self.name;
        let err = move |e: TractError| RuntimeError::new(name, format!("{e:#}"));
        let mut values = HashMap::new();
        for (s, &v) in self.symbols.iter().zip(sizes) {
            values.insert(s.symbol.clone(), TDim::Val(v as i64));
        }
        let plan: Plan = self
            .model
            .set_symbols(&values)
            .and_then(|m| m.into_optimized())
            .and_then(|m| m.into_runnable())
            .map_err(err)?;
        let states = Pool::new(self.prepared, move || plan.spawn().map_err(err))?;
        Ok(Specialised { states })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// y = x · W with x [batch, 3] symbolic in batch.
    fn matmul_model() -> TypedModel {
        let mut m = TypedModel::default();
        let batch = m.symbols.sym("batch");
        let x = m
            .add_source("x", f32::fact(&[TDim::Sym(batch), TDim::Val(3)]))
            .expect("source");
        let w = m
            .add_const("w", tensor2(&[[1f32, 2.0], [3.0, 4.0], [5.0, 6.0]]))
            .expect("const");
        let y = m
            .wire_node(
                "y",
                tract_onnx::tract_core::ops::einsum::EinSum::new("bk,kn->bn".parse().expect("axes"), f32::datum_type()),
                &[x, w],
            )
            .expect("einsum");
        m.select_output_outlets(&y).expect("outputs");
        m.into_decluttered().expect("declutter")
    }

    #[test]
    fn one_plan_per_size_and_the_same_answer_as_the_symbolic_graph() {
        let plans = SpecialisedPlans::new("test", matmul_model(), 1).expect("plans");
        assert_eq!(plans.sizes_of(&[&[4, 3]]).expect("sizes"), vec![4]);
        let x = Tensor::from_shape(&[2, 3], &[1f32, 0.0, 0.0, 0.0, 1.0, 1.0]).expect("x");
        let sized = plans.get(&[2]).expect("plan");
        let mut state = sized.state().expect("state");
        let y = state.run(tvec![x.into()]).expect("run");
        let view = y[0].try_as_plain_ram().expect("plain");
        assert_eq!(view.as_slice::<f32>().expect("f32"), &[1.0, 2.0, 8.0, 10.0]);
        drop(state);
        plans.get(&[2]).expect("again");
        plans.get(&[5]).expect("other size");
        assert_eq!(plans.held(), 2);
    }

    #[test]
    fn a_wrong_rank_is_an_error_naming_the_axis() {
        let plans = SpecialisedPlans::new("test", matmul_model(), 1).expect("plans");
        let e = plans.sizes_of(&[&[]]).expect_err("no axis 0");
        assert!(e.to_string().contains("axis 0"), "{e}");
    }

    #[test]
    fn the_least_recently_used_plan_goes_first() {
        let mut plans = SpecialisedPlans::new("test", matmul_model(), 1).expect("plans");
        plans.max_plans = 2;
        plans.get(&[1]).expect("1");
        plans.get(&[2]).expect("2");
        plans.get(&[1]).expect("1 again");
        plans.get(&[3]).expect("3 evicts 2");
        let cache = plans.cache.lock().expect("lock");
        let mut held: Vec<_> = cache.plans.keys().cloned().collect();
        held.sort();
        assert_eq!(held, vec![vec![1], vec![3]]);
    }
}
