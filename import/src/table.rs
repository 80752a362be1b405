//! Columnar tables from Arrow IPC (`.feather`) and Parquet files: the columns Argoverse 2
//! stores, read by name into plain vectors. Numbers of any width (half floats included) come
//! out as f64, integers as i64, dictionary or plain strings as `String`; a null or a column of
//! the wrong kind is an error naming the file, the column and the row.

use crate::error::{ImportError, Result};
use arrow::array::{Array, ArrayRef, AsArray, RecordBatch};
use arrow::datatypes::{DataType, Float64Type, Int64Type};
use std::path::{Path, PathBuf};

/// All record batches of one file.
pub struct Table {
    path: PathBuf,
    batches: Vec<RecordBatch>,
}

/// Runs a reader of untrusted bytes, turning a panic inside the Arrow or Parquet crates (their
/// decoders assert on some malformed inputs) into an error that names the file.
fn guarded<T>(path: &Path, read: impl FnOnce() -> std::result::Result<T, String>) -> Result<T> {
    let outcome = std::panic::catch_unwind(std::panic::AssertUnwindSafe(read));
    match outcome {
        Ok(r) => r.map_err(|m| ImportError::format(path, m)),
        Err(_) => Err(ImportError::format(path, "malformed file (the decoder gave up)")),
    }
}

fn open(path: &Path) -> Result<std::fs::File> {
    std::fs::File::open(path).map_err(|e| ImportError::io(path, e))
}

impl Table {
    /// Reads an Arrow IPC file (Feather v2), LZ4-compressed or not.
    pub fn read_feather(path: &Path) -> Result<Table> {
        let file = open(path)?;
        let batches = guarded(path, || {
            let reader = arrow::ipc::reader::FileReader::try_new(std::io::BufReader::new(file), None)
                .map_err(|e| format!("not an Arrow IPC (feather) file: {e}"))?;
            reader
                .collect::<std::result::Result<Vec<_>, _>>()
                .map_err(|e| format!("corrupt Arrow IPC record batch: {e}"))
        })?;
        Ok(Table {
            path: path.to_path_buf(),
            batches,
        })
    }

    /// Reads a Parquet file through its Arrow reader.
    pub fn read_parquet(path: &Path) -> Result<Table> {
        let file = open(path)?;
        let batches = guarded(path, || {
            let reader = parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder::try_new(file)
                .and_then(|b| b.build())
                .map_err(|e| format!("not a Parquet file: {e}"))?;
            reader
                .collect::<std::result::Result<Vec<_>, _>>()
                .map_err(|e| format!("corrupt Parquet data: {e}"))
        })?;
        Ok(Table {
            path: path.to_path_buf(),
            batches,
        })
    }

    pub fn len(&self) -> usize {
        self.batches.iter().map(|b| b.num_rows()).sum()
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    fn error(&self, reason: String) -> ImportError {
        ImportError::format(&self.path, reason)
    }

    /// The column's chunks, one per batch, cast to `to` where `accept` admits the stored type.
    fn chunks(&self, name: &str, kind: &str, accept: fn(&DataType) -> bool, to: &DataType) -> Result<Vec<ArrayRef>> {
        let mut out = Vec::with_capacity(self.batches.len());
        let mut row = 0;
        for b in &self.batches {
            let col = b
                .column_by_name(name)
                .ok_or_else(|| self.error(format!("has no column `{name}`")))?;
            if !accept(col.data_type()) {
                return Err(self.error(format!("column `{name}` holds {}, expected {kind}", col.data_type())));
            }
            if col.null_count() > 0 {
                let at = (0..col.len()).find(|&i| col.is_null(i)).unwrap_or(0);
                return Err(self.error(format!("column `{name}` is null at row {}", row + at)));
            }
            let cast = arrow::compute::cast(col, to)
                .map_err(|e| self.error(format!("column `{name}` does not read as {kind}: {e}")))?;
            row += col.len();
            out.push(cast);
        }
        Ok(out)
    }

    /// A numeric column (floats of any width, integers) as f64.
    pub fn f64s(&self, name: &str) -> Result<Vec<f64>> {
        let chunks = self.chunks(name, "numbers", |t| t.is_numeric(), &DataType::Float64)?;
        Ok(chunks
            .iter()
            .flat_map(|c| c.as_primitive::<Float64Type>().values().iter().copied())
            .collect())
    }

    /// An integer column as i64.
    pub fn i64s(&self, name: &str) -> Result<Vec<i64>> {
        let chunks = self.chunks(name, "integers", |t| t.is_integer(), &DataType::Int64)?;
        Ok(chunks
            .iter()
            .flat_map(|c| c.as_primitive::<Int64Type>().values().iter().copied())
            .collect())
    }

    /// A string column (plain or dictionary-encoded).
    pub fn strings(&self, name: &str) -> Result<Vec<String>> {
        fn is_text(t: &DataType) -> bool {
            match t {
                DataType::Utf8 | DataType::LargeUtf8 | DataType::Utf8View => true,
                DataType::Dictionary(_, v) => is_text(v),
                _ => false,
            }
        }
        let chunks = self.chunks(name, "strings", is_text, &DataType::Utf8)?;
        Ok(chunks
            .iter()
            .flat_map(|c| c.as_string::<i32>().iter().map(|s| s.unwrap_or_default().to_string()))
            .collect())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use arrow::array::{Float16Array, Int64Array, StringArray};
    use arrow::datatypes::{Field, Schema};
    use std::sync::Arc;

    fn write_feather(path: &Path, batch: &RecordBatch, lz4: bool) {
        let file = std::fs::File::create(path).unwrap();
        let opts = arrow::ipc::writer::IpcWriteOptions::default()
            .try_with_compression(lz4.then_some(arrow::ipc::CompressionType::LZ4_FRAME))
            .unwrap();
        let mut w = arrow::ipc::writer::FileWriter::try_new_with_options(file, &batch.schema(), opts).unwrap();
        w.write(batch).unwrap();
        w.finish().unwrap();
    }

    fn batch() -> RecordBatch {
        let schema = Schema::new(vec![
            Field::new("x", DataType::Float16, false),
            Field::new("t", DataType::Int64, false),
            Field::new("name", DataType::Utf8, true),
        ]);
        RecordBatch::try_new(
            Arc::new(schema),
            vec![
                Arc::new(Float16Array::from(vec![half_of(1.5), half_of(-2.25)])),
                Arc::new(Int64Array::from(vec![7, 9])),
                Arc::new(StringArray::from(vec![Some("a"), None])),
            ],
        )
        .unwrap()
    }

    /// A half float from an f32 through Arrow's own cast (the test needs no `half` crate).
    fn half_of(v: f32) -> <arrow::datatypes::Float16Type as arrow::datatypes::ArrowPrimitiveType>::Native {
        let a = arrow::array::Float32Array::from(vec![v]);
        let h = arrow::compute::cast(&a, &DataType::Float16).unwrap();
        h.as_primitive::<arrow::datatypes::Float16Type>().value(0)
    }

    #[test]
    fn feather_columns_read_by_kind_and_mistakes_name_the_column() {
        let dir = tempfile::tempdir().unwrap();
        for lz4 in [false, true] {
            let path = dir.path().join(format!("t{lz4}.feather"));
            write_feather(&path, &batch(), lz4);
            let t = Table::read_feather(&path).unwrap();
            assert_eq!(t.len(), 2);
            assert_eq!(t.f64s("x").unwrap(), vec![1.5, -2.25]);
            assert_eq!(t.i64s("t").unwrap(), vec![7, 9]);
            assert_eq!(t.f64s("t").unwrap(), vec![7.0, 9.0]);
            let e = t.strings("name").unwrap_err().to_string();
            assert!(
                e.contains("column `name` is null at row 1") && e.contains(&path.display().to_string()),
                "{e}"
            );
            let e = t.i64s("x").unwrap_err().to_string();
            assert!(e.contains("column `x` holds Float16, expected integers"), "{e}");
            assert!(t
                .f64s("missing")
                .unwrap_err()
                .to_string()
                .contains("has no column `missing`"));
        }
    }

    #[test]
    fn garbage_and_truncated_files_are_errors_naming_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("t.feather");
        write_feather(&path, &batch(), true);
        let good = std::fs::read(&path).unwrap();
        std::fs::write(&path, &good[..good.len() / 2]).unwrap();
        let e = Table::read_feather(&path).err().unwrap().to_string();
        assert!(e.starts_with(&path.display().to_string()), "{e}");
        std::fs::write(&path, b"not arrow at all").unwrap();
        assert!(Table::read_feather(&path).is_err());
        assert!(Table::read_parquet(&path)
            .err()
            .unwrap()
            .to_string()
            .contains("not a Parquet file"));
        let gone = dir.path().join("gone.feather");
        assert!(Table::read_feather(&gone)
            .err()
            .unwrap()
            .to_string()
            .contains("gone.feather"));
    }
}
