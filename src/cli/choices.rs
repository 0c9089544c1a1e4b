//! Value lists of the command line that mirror library types, so the
//! library (and the Python package built on it) does not depend on clap.

use uada::data::convert::Format;
use uada::data::io::Codec;

/// `--compression`: the Parquet codec of written files.
#[derive(Clone, Copy, clap::ValueEnum)]
pub enum CliCodec {
    Zstd,
    Snappy,
    None,
}

impl From<CliCodec> for Codec {
    fn from(c: CliCodec) -> Codec {
        match c {
            CliCodec::Zstd => Codec::Zstd,
            CliCodec::Snappy => Codec::Snappy,
            CliCodec::None => Codec::None,
        }
    }
}

/// `uada convert --format`: the input format.
#[derive(Clone, Copy, clap::ValueEnum)]
pub enum CliFormat {
    D4rl,
    Minari,
    Npz,
    Csv,
    ParquetFlat,
}

impl From<CliFormat> for Format {
    fn from(f: CliFormat) -> Format {
        match f {
            CliFormat::D4rl => Format::D4rl,
            CliFormat::Minari => Format::Minari,
            CliFormat::Npz => Format::Npz,
            CliFormat::Csv => Format::Csv,
            CliFormat::ParquetFlat => Format::ParquetFlat,
        }
    }
}
