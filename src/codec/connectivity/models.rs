//! Adaptive models shared, in identical order of use, by encoder and decoder.

use crate::codec::entropy::{BitModel, IntModel, RangeDecoder, RangeEncoder, SymbolModel};

pub(crate) const SYM_C: u32 = 0;
pub(crate) const SYM_L: u32 = 1;
pub(crate) const SYM_E: u32 = 2;
pub(crate) const SYM_R: u32 = 3;
pub(crate) const SYM_S: u32 = 4;
pub(crate) const SYM_M: u32 = 5;
/// Context value before the first symbol.
const SYM_START: u32 = 6;
const SYM_CONTEXTS: usize = 7;

pub(crate) struct Models {
    /// CLERS symbols in the context of the two previous symbols (runs of C/R dominate).
    symbol: Vec<SymbolModel>,
    prev: [u32; 2],
    pub header: IntModel,
    pub preserve: BitModel,
    pub component: BitModel,
    /// Whether the tip of a C is a dummy vertex (closes a boundary loop).
    pub dummy: BitModel,
    /// Flip bit in the context of the previous flip bit (flipped regions are contiguous).
    flip: [BitModel; 2],
    prev_flip: usize,
    pub s_dir: BitModel,
    pub s_dist: IntModel,
    pub m_depth: IntModel,
    pub m_offset: IntModel,
    pub extra_count: IntModel,
    pub extra: [IntModel; 3],
}

impl Models {
    pub fn new() -> Self {
        Models {
            symbol: vec![SymbolModel::new(3); SYM_CONTEXTS * SYM_CONTEXTS],
            prev: [SYM_START; 2],
            header: IntModel::new(),
            preserve: BitModel::default(),
            component: BitModel::default(),
            dummy: BitModel::default(),
            flip: [BitModel::default(); 2],
            prev_flip: 0,
            s_dir: BitModel::default(),
            s_dist: IntModel::new(),
            m_depth: IntModel::new(),
            m_offset: IntModel::new(),
            extra_count: IntModel::new(),
            extra: [IntModel::new(), IntModel::new(), IntModel::new()],
        }
    }

    fn context(&self) -> usize {
        self.prev[1] as usize * SYM_CONTEXTS + self.prev[0] as usize
    }

    pub fn encode_symbol(&mut self, enc: &mut RangeEncoder, s: u32) {
        let c = self.context();
        self.symbol[c].encode(enc, s);
        self.prev = [s, self.prev[0]];
    }

    /// Returns the raw symbol (values above `SYM_M` are corrupt; the caller rejects them).
    pub fn decode_symbol(&mut self, dec: &mut RangeDecoder) -> u32 {
        let c = self.context();
        let s = self.symbol[c].decode(dec);
        self.prev = [s.min(SYM_START - 1), self.prev[0]];
        s
    }

    pub fn encode_flip(&mut self, enc: &mut RangeEncoder, flipped: bool) {
        enc.encode_bit(&mut self.flip[self.prev_flip], flipped);
        self.prev_flip = flipped as usize;
    }

    pub fn decode_flip(&mut self, dec: &mut RangeDecoder) -> bool {
        let f = dec.decode_bit(&mut self.flip[self.prev_flip]);
        self.prev_flip = f as usize;
        f
    }
}
