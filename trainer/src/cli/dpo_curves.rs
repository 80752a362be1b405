//! The DPO curves: a run's loss and validation PDMS, and several runs side by side (the paper's
//! Fig. 3).

use super::curves::{self, PlotError, Series};
use std::path::Path;
use tisa_trainer::dpo::{read_dpo_metrics, DpoRecord, DPO_LOSS_CURVE, DPO_VAL_CURVE};

fn loss_series(name: &str, records: &[DpoRecord]) -> Series {
    Series {
        name: name.to_string(),
        points: records
            .iter()
            .filter_map(|r| r.loss.map(|l| (r.step as f64, l)))
            .collect(),
    }
}

fn val_series(name: &str, records: &[DpoRecord]) -> Series {
    Series {
        name: name.to_string(),
        points: records
            .iter()
            .filter_map(|r| r.val.map(|v| (r.step as f64, v.pdms)))
            .collect(),
    }
}

/// `dpo-loss.png` (and `dpo-val-pdms.png` when validated) of one run.
pub fn plot_dpo_run(run_dir: &Path) -> Result<(), PlotError> {
    let records = read_dpo_metrics(run_dir)?;
    curves::plot(
        &run_dir.join(DPO_LOSS_CURVE),
        "DPO loss",
        "iteration",
        "loss",
        &[loss_series("loss", &records)],
    )?;
    let val = val_series("val PDMS", &records);
    if !val.points.is_empty() {
        curves::plot(
            &run_dir.join(DPO_VAL_CURVE),
            "validation PDMS",
            "iteration",
            "PDMS",
            &[val],
        )?;
    }
    Ok(())
}

/// The paper's Fig. 3 for named runs: val PDMS vs iteration on one plot, DPO loss on another.
pub fn plot_comparison(runs: &[(String, std::path::PathBuf)], out_dir: &Path) -> Result<(), PlotError> {
    std::fs::create_dir_all(out_dir).map_err(|e| PlotError::Draw {
        path: out_dir.display().to_string(),
        message: e.to_string(),
    })?;
    let mut losses = Vec::new();
    let mut vals = Vec::new();
    for (name, dir) in runs {
        let records = read_dpo_metrics(dir)?;
        losses.push(loss_series(name, &records));
        vals.push(val_series(name, &records));
    }
    curves::plot(
        &out_dir.join(DPO_VAL_CURVE),
        "validation PDMS during DPO",
        "iteration",
        "PDMS",
        &vals,
    )?;
    curves::plot(&out_dir.join(DPO_LOSS_CURVE), "DPO loss", "iteration", "loss", &losses)
}
