//! `trainer probe-tisa`: is the alignment token used? The model is evaluated as trained and with
//! TISA's attended term removed (its output projection zeroed, so Ego_{t+k} = p_k, the prospective
//! token), on the same scenes; a model that ignores TISA scores the same both ways.

use crate::data::ExampleSource;
use crate::eval::{evaluate_model, EvalError, EvalOptions, EvalReport};
use crate::model::TisaPlanner;
use serde::Serialize;

#[derive(Debug, Clone, Serialize)]
pub struct TisaProbe {
    pub with_tisa: EvalReport,
    pub without_attended_term: EvalReport,
}

/// `Some` for a model with a residual TISA; `None` when it has no TISA, or the literal one (whose
/// output is all attended term, so there is nothing to remove but the token itself).
pub fn probe_tisa(
    model: &TisaPlanner,
    label: &str,
    step: usize,
    source: &dyn ExampleSource,
    opts: &EvalOptions,
) -> Result<Option<TisaProbe>, EvalError> {
    match &model.tisa {
        Some(t) if t.residual => {}
        _ => return Ok(None),
    }
    let with_tisa = evaluate_model(model, label, step, source, opts)?;
    let mut bypassed = model.clone();
    if let Some(t) = bypassed.tisa.as_mut() {
        t.out.weight = t.out.weight.clone().map(|w| w.zeros_like());
        t.out.bias = t.out.bias.clone().map(|b| b.map(|b| b.zeros_like()));
    }
    let without_attended_term = evaluate_model(&bypassed, label, step, source, opts)?;
    Ok(Some(TisaProbe {
        with_tisa,
        without_attended_term,
    }))
}
