//! The codec of a detail level: which representation its frames use, and
//! the ids the level header stores for it. Level files (level.rs) and
//! frame bytes (frame.rs) both depend on this; it depends on neither.

/// Codec ids of earlier layouts, no longer written or read, and what they
/// were.
pub(super) const RETIRED_CODECS: [(u32, &str); 4] = [
    (1, "lossless, zstd planes"),
    (2, "quantised, zstd planes"),
    (3, "lossless, raw low bytes"),
    (4, "quantised, bit-packed"),
];
/// Codec id: lossless f64, each block's values as integer multiples of its
/// smallest unit in the last place, bit-packed (see store/frame.rs).
pub const CODEC_LOSSLESS: u32 = 5;
/// Codec id in the header flags: quantised integers packed per block like
/// codec 5's fields, each value rounded to the nearest multiple of a step
/// (stored as an f64 right after the header). Error per value at most
/// step / 2.
pub const CODEC_QUANTIZED: u32 = 6;

/// How a level's values are represented.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Codec {
    /// Every f64 bit.
    Lossless,
    /// Multiples of `step`; decoded values are within `step / 2`.
    Quantized { step: f64 },
}

impl Codec {
    pub(super) fn id(&self) -> u32 {
        match self {
            Codec::Lossless => CODEC_LOSSLESS,
            Codec::Quantized { .. } => CODEC_QUANTIZED,
        }
    }

    /// The largest error a decoded value can have.
    pub fn max_error(&self) -> f64 {
        match self {
            Codec::Lossless => 0.0,
            Codec::Quantized { step } => 0.5 * step,
        }
    }
}
