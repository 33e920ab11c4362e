//! Parquet files of a LeRobot dataset: written with every writer property set (so the same
//! rows give the same bytes: no library version or writer name varies), read back with errors
//! that name the file, and the typed columns LeRobot uses (Hugging Face `datasets` storage:
//! a fixed-length `Sequence` is a fixed-size list, an `Image` a struct `{bytes, path}`).

use super::error::LeRobotError;
use arrow_array::cast::AsArray;
use arrow_array::types::{Float32Type, Float64Type, Int64Type};
use arrow_array::{
    Array, ArrayRef, BinaryArray, BooleanArray, FixedSizeListArray, Float32Array, Float64Array,
    Int64Array, RecordBatch, StringArray, StructArray,
};
use arrow_schema::{DataType, Field, Fields, Schema};
use parquet::arrow::ArrowWriter;
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
use parquet::basic::Compression;
use parquet::file::metadata::KeyValue;
use parquet::file::properties::{WriterProperties, WriterVersion};
use std::path::Path;
use std::sync::Arc;

/// What every Parquet file of the dataset is written with. `created_by` is fixed (the Parquet
/// library would write its own version there); Snappy is LeRobot's codec.
fn writer_properties(key_value: Vec<KeyValue>) -> WriterProperties {
    WriterProperties::builder()
        .set_created_by("gra-repro".to_string())
        .set_writer_version(WriterVersion::PARQUET_1_0)
        .set_compression(Compression::SNAPPY)
        .set_max_row_group_row_count(None)
        .set_max_row_group_bytes(None)
        .set_key_value_metadata((!key_value.is_empty()).then_some(key_value))
        .build()
}

/// Writes `groups` (one row group each, all with `schema`) to `path`, with `key_value`
/// metadata (e.g. `huggingface`, `pandas`) in that order.
pub(super) fn write_parquet(
    path: &Path,
    schema: &Arc<Schema>,
    groups: &[RecordBatch],
    key_value: Vec<KeyValue>,
) -> Result<(), LeRobotError> {
    let fail = |e: parquet::errors::ParquetError| {
        LeRobotError::new(
            path,
            format!("could not be written as Parquet: {e}"),
            "check that the folder is writable and the disk not full",
        )
    };
    if let Some(parent) = path.parent() {
        std::fs::create_dir_all(parent).map_err(|e| io_error(parent, &e))?;
    }
    // pyarrow takes a file's schema metadata from the embedded Arrow schema (`ARROW:schema`),
    // so the entries go there too. One entry at most: the Arrow schema keeps its metadata in a
    // hash map, whose order would vary.
    assert!(key_value.len() <= 1, "one metadata entry per file");
    let metadata: std::collections::HashMap<String, String> = (key_value.iter())
        .filter_map(|kv| Some((kv.key.clone(), kv.value.clone()?)))
        .collect();
    let schema = Arc::new(schema.as_ref().clone().with_metadata(metadata));
    let file = std::fs::File::create(path).map_err(|e| io_error(path, &e))?;
    let mut writer = ArrowWriter::try_new(file, schema.clone(), Some(writer_properties(key_value)))
        .map_err(fail)?;
    for group in groups {
        let group = group.clone().with_schema(schema.clone()).map_err(|e| {
            LeRobotError::new(
                path,
                format!("rows do not fit the schema: {e}"),
                "report it",
            )
        })?;
        writer.write(&group).map_err(fail)?;
        writer.flush().map_err(fail)?;
    }
    writer.close().map_err(fail)?;
    Ok(())
}

pub(super) fn io_error(path: &Path, error: &std::io::Error) -> LeRobotError {
    LeRobotError::new(
        path,
        error.to_string(),
        "check the path and its permissions",
    )
}

/// Every row of the Parquet file at `path`, one batch per row group.
pub(super) fn read_parquet(path: &Path) -> Result<Vec<RecordBatch>, LeRobotError> {
    let bad = |detail: String| {
        LeRobotError::new(
            path,
            format!("is not a readable Parquet file: {detail}"),
            "the file is truncated or damaged: copy the dataset again, or export it again \
             (data.lerobot_export)",
        )
    };
    let file = std::fs::File::open(path).map_err(|e| {
        LeRobotError::new(
            path,
            e.to_string(),
            "the dataset's metadata names this file: copy the whole dataset folder",
        )
    })?;
    // Nothing a page header declares is allocated unless the file can hold it.
    super::page_check::check_pages(&file).map_err(bad)?;
    let read = || -> Result<Vec<RecordBatch>, String> {
        let reader = ParquetRecordBatchReaderBuilder::try_new(file)
            .map_err(|e| e.to_string())?
            .build()
            .map_err(|e| e.to_string())?;
        reader
            .map(|batch| batch.map_err(|e| e.to_string()))
            .collect()
    };
    // The parquet crate asserts some invariants of a file instead of returning an error (a
    // dictionary-encoded page in a column chunk without a dictionary page panics in its
    // decoder; found by tests/fuzz_readers.rs), so a damaged file's panic becomes this file's
    // error. Nothing outlives the closure: the reader and its buffers are dropped on unwind.
    match std::panic::catch_unwind(std::panic::AssertUnwindSafe(read)) {
        Ok(batches) => batches.map_err(bad),
        Err(panic) => {
            let text = panic
                .downcast_ref::<String>()
                .cloned()
                .or_else(|| panic.downcast_ref::<&str>().map(|s| s.to_string()))
                .unwrap_or_else(|| "an internal check failed".to_string());
            Err(bad(format!("the Parquet reader stopped on it ({text})")))
        }
    }
}

/// The `key` entry of the file's key-value metadata.
#[cfg(test)]
pub(super) fn key_value_of(path: &Path, key: &str) -> Option<String> {
    let file = std::fs::File::open(path).ok()?;
    let builder = ParquetRecordBatchReaderBuilder::try_new(file).ok()?;
    let metadata = builder.metadata().file_metadata().key_value_metadata()?;
    metadata
        .iter()
        .find(|kv| kv.key == key)
        .and_then(|kv| kv.value.clone())
}

// ---- Writing columns ----

fn item(data_type: DataType) -> Arc<Field> {
    Arc::new(Field::new("item", data_type, true))
}

/// The Arrow type of a LeRobot feature: a scalar for shape `[1]`, a fixed-size list otherwise
/// (only 1-D shapes are written here), the `{bytes, path}` struct for `image`.
pub(super) fn arrow_type(dtype: &str, len: usize) -> DataType {
    let scalar = match dtype {
        "float64" => DataType::Float64,
        "float32" => DataType::Float32,
        "int64" => DataType::Int64,
        "bool" => DataType::Boolean,
        "string" => DataType::Utf8,
        "image" => return DataType::Struct(image_fields()),
        other => unreachable!("no feature of dtype {other} is written"),
    };
    if len == 1 {
        scalar
    } else {
        DataType::FixedSizeList(item(scalar), len as i32)
    }
}

fn image_fields() -> Fields {
    Fields::from(vec![
        Field::new("bytes", DataType::Binary, true),
        Field::new("path", DataType::Utf8, true),
    ])
}

pub(super) fn f64_list(values: Vec<f64>, width: usize) -> ArrayRef {
    Arc::new(FixedSizeListArray::new(
        item(DataType::Float64),
        width as i32,
        Arc::new(Float64Array::from(values)),
        None,
    ))
}

pub(super) fn f32_list(values: Vec<f32>, width: usize) -> ArrayRef {
    Arc::new(FixedSizeListArray::new(
        item(DataType::Float32),
        width as i32,
        Arc::new(Float32Array::from(values)),
        None,
    ))
}

pub(super) fn i64_column(values: Vec<i64>) -> ArrayRef {
    Arc::new(Int64Array::from(values))
}

pub(super) fn f32_column(values: Vec<f32>) -> ArrayRef {
    Arc::new(Float32Array::from(values))
}

pub(super) fn bool_column(values: Vec<bool>) -> ArrayRef {
    Arc::new(BooleanArray::from(values))
}

pub(super) fn string_column(values: Vec<&str>) -> ArrayRef {
    Arc::new(StringArray::from(values))
}

/// The `image` column: the encoded bytes embedded, no path (as `datasets` embeds images).
pub(super) fn image_column(encoded: &[Vec<u8>]) -> ArrayRef {
    let bytes: Vec<&[u8]> = encoded.iter().map(|b| b.as_slice()).collect();
    let paths = StringArray::new_null(encoded.len());
    Arc::new(StructArray::new(
        image_fields(),
        vec![Arc::new(BinaryArray::from_vec(bytes)), Arc::new(paths)],
        None,
    ))
}

// ---- Reading columns ----

/// Reads typed columns of one batch of the file `file`, naming the file and column in errors.
pub(super) struct Columns<'a> {
    pub batch: &'a RecordBatch,
    pub file: &'a Path,
}

impl<'a> Columns<'a> {
    fn wrong(&self, name: &str, detail: String) -> LeRobotError {
        LeRobotError::new(
            self.file,
            format!("column `{name}` {detail}"),
            "the dataset does not have the features gra-repro reads (docs/formats.md, \
             \"LeRobot datasets\"): export it with data.lerobot_export",
        )
    }

    pub fn column(&self, name: &str) -> Result<&'a ArrayRef, LeRobotError> {
        let batch: &'a RecordBatch = self.batch;
        let present: Vec<String> = (batch.schema().fields().iter())
            .map(|f| f.name().clone())
            .collect();
        batch.column_by_name(name).ok_or_else(|| {
            self.wrong(
                name,
                format!("is missing (columns: {})", present.join(", ")),
            )
        })
    }

    fn no_nulls(&self, name: &str, array: &dyn Array) -> Result<(), LeRobotError> {
        if array.null_count() > 0 {
            return Err(self.wrong(name, format!("has {} empty values", array.null_count())));
        }
        Ok(())
    }

    pub fn i64s(&self, name: &str) -> Result<Vec<i64>, LeRobotError> {
        let column = self.column(name)?;
        self.no_nulls(name, column)?;
        match column.data_type() {
            DataType::Int64 => Ok(column.as_primitive::<Int64Type>().values().to_vec()),
            other => Err(self.wrong(name, format!("is {other}, not int64"))),
        }
    }

    pub fn f32s(&self, name: &str) -> Result<Vec<f32>, LeRobotError> {
        let column = self.column(name)?;
        self.no_nulls(name, column)?;
        match column.data_type() {
            DataType::Float32 => Ok(column.as_primitive::<Float32Type>().values().to_vec()),
            other => Err(self.wrong(name, format!("is {other}, not float32"))),
        }
    }

    pub fn f64s(&self, name: &str) -> Result<Vec<f64>, LeRobotError> {
        let column = self.column(name)?;
        self.no_nulls(name, column)?;
        match column.data_type() {
            DataType::Float64 => Ok(column.as_primitive::<Float64Type>().values().to_vec()),
            DataType::Float32 => Ok((column.as_primitive::<Float32Type>().values().iter())
                .map(|&v| f64::from(v))
                .collect()),
            other => Err(self.wrong(name, format!("is {other}, not float64"))),
        }
    }

    pub fn strings(&self, name: &str) -> Result<Vec<String>, LeRobotError> {
        let column = self.column(name)?;
        self.no_nulls(name, column)?;
        // pandas writes `large_string`, gra-repro `string`.
        if let Some(strings) = column.as_string_opt::<i32>() {
            return Ok(strings
                .iter()
                .map(|s| s.unwrap_or("").to_string())
                .collect());
        }
        match column.as_string_opt::<i64>() {
            Some(strings) => Ok(strings
                .iter()
                .map(|s| s.unwrap_or("").to_string())
                .collect()),
            None => Err(self.wrong(name, format!("is {}, not string", column.data_type()))),
        }
    }

    /// A fixed-length vector feature of `width` values per row, as f64 (float32 values of a
    /// foreign dataset are widened).
    pub fn vectors(&self, name: &str, width: usize) -> Result<Vec<f64>, LeRobotError> {
        let column = self.column(name)?;
        self.no_nulls(name, column)?;
        let Some(list) = column.as_fixed_size_list_opt() else {
            return Err(self.wrong(
                name,
                format!("is {}, not a fixed-size list", column.data_type()),
            ));
        };
        if list.value_length() as usize != width {
            return Err(self.wrong(
                name,
                format!(
                    "holds {} values per frame, not {width}",
                    list.value_length()
                ),
            ));
        }
        let values = list.values();
        self.no_nulls(name, values)?;
        let offset = list.offset() * width;
        let count = list.len() * width;
        match values.data_type() {
            DataType::Float64 => {
                Ok(values.as_primitive::<Float64Type>().values()[offset..offset + count].to_vec())
            }
            DataType::Float32 => Ok(values.as_primitive::<Float32Type>().values()
                [offset..offset + count]
                .iter()
                .map(|&v| v as f64)
                .collect()),
            other => Err(self.wrong(name, format!("holds {other}, not float64 or float32"))),
        }
    }

    /// The encoded frames of an `image` feature (`{bytes, path}` with the bytes embedded).
    pub fn images(&self, name: &str) -> Result<Vec<&'a [u8]>, LeRobotError> {
        let column = self.column(name)?;
        let Some(image) = column.as_struct_opt() else {
            return Err(self.wrong(
                name,
                format!(
                    "is {}, not an image struct {{bytes, path}}",
                    column.data_type()
                ),
            ));
        };
        let Some(bytes) = image
            .column_by_name("bytes")
            .and_then(|b| b.as_binary_opt::<i32>())
        else {
            return Err(self.wrong(name, "has no binary `bytes` field".into()));
        };
        if bytes.null_count() > 0 {
            return Err(self.wrong(
                name,
                "holds frames by path, not embedded bytes (embed them, as LeRobot's \
                 `push_to_hub` does)"
                    .into(),
            ));
        }
        Ok(bytes.iter().map(|b| b.unwrap_or_default()).collect())
    }
}
