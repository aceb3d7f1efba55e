//! Adaptive binary range coding (the LZMA coder) and the integer models built on it.
//!
//! Every symbol of the stream goes through [`RangeEncoder`] as a sequence of binary
//! decisions, each with an adaptive probability ([`BitModel`]). Integers use an
//! adaptive Exp-Golomb model ([`IntModel`]): the bit length through a bit tree, the
//! top mantissa bits adaptive, the rest near-uniform. The decoder is safe on any
//! bytes: reading past the end yields zeros and sets [`RangeDecoder::overrun`], which
//! callers turn into an error.

const PROB_BITS: u32 = 12;
const PROB_ONE: u32 = 1 << PROB_BITS;
const MOVE_BITS: u32 = 5;
const TOP: u32 = 1 << 24;

/// An adaptive probability that the next bit is 0.
#[derive(Clone, Copy, Debug)]
pub struct BitModel(u16);

impl Default for BitModel {
    fn default() -> Self {
        BitModel((PROB_ONE / 2) as u16)
    }
}

/// Writes binary decisions into bytes.
pub struct RangeEncoder {
    low: u64,
    range: u32,
    cache: u8,
    cache_size: u64,
    out: Vec<u8>,
    /// What the models coded, when asked for ([`RangeEncoder::recording`]); `None` costs one
    /// untaken branch per model call.
    recording: Option<Box<Recording>>,
}

/// The kind of model that coded a recorded value.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum SymbolKind {
    /// A [`BitModel`] through [`RangeEncoder::encode_bit`] (values 0 and 1).
    Bit,
    /// A [`SymbolModel`] of `2^bits` symbols.
    Symbol { bits: u32 },
    /// [`IntModel::encode_unsigned`].
    Unsigned,
    /// [`IntModel::encode_signed`].
    Signed,
}

/// The values the models coded, in coding order, each with its context: one context per
/// model instance (told apart by its address and kind while the encoder lives; a model
/// dropped and another made at the same place would share one, which only the stage-local
/// flags of one section could do). For comparing entropy coders on the same symbols; the
/// decoder never sees any of this.
#[derive(Clone, Debug, Default)]
pub struct Recording {
    /// (context, value) in coding order.
    pub symbols: Vec<(u32, i64)>,
    /// The kind of each context, by context id (ids in order of first use).
    pub contexts: Vec<SymbolKind>,
    ids: std::collections::HashMap<(SymbolKind, usize), u32>,
}

impl Recording {
    fn push<T>(&mut self, kind: SymbolKind, model: &T, value: i64) {
        // The address only names the model; nothing is read through it.
        let key = (kind, model as *const T as usize);
        let next = self.contexts.len() as u32;
        let id = *self.ids.entry(key).or_insert(next);
        if id == next {
            self.contexts.push(kind);
        }
        self.symbols.push((id, value));
    }
}

impl Default for RangeEncoder {
    fn default() -> Self {
        Self::new()
    }
}

impl RangeEncoder {
    pub fn new() -> Self {
        RangeEncoder { low: 0, range: u32::MAX, cache: 0, cache_size: 1, out: Vec::new(), recording: None }
    }

    /// An encoder that also records every value the models code (see [`Recording`]); the
    /// bytes are the same as without.
    pub fn recording() -> Self {
        RangeEncoder { recording: Some(Box::default()), ..Self::new() }
    }

    /// Flushes; returns the coded bytes and what was recorded (`None` unless made by
    /// [`RangeEncoder::recording`]).
    pub fn finish_recorded(mut self) -> (Vec<u8>, Option<Recording>) {
        let r = self.recording.take().map(|b| *b);
        (self.finish(), r)
    }

    #[inline]
    fn record<T>(&mut self, kind: SymbolKind, model: &T, value: i64) {
        if let Some(r) = self.recording.as_deref_mut() {
            r.push(kind, model, value);
        }
    }

    fn shift_low(&mut self) {
        if self.low < 0xFF00_0000 || self.low >= 1 << 32 {
            let carry = (self.low >> 32) as u8;
            let mut temp = self.cache;
            loop {
                self.out.push(temp.wrapping_add(carry));
                temp = 0xFF;
                self.cache_size -= 1;
                if self.cache_size == 0 {
                    break;
                }
            }
            self.cache = ((self.low >> 24) & 0xFF) as u8;
        }
        self.cache_size += 1;
        self.low = (self.low & 0x00FF_FFFF) << 8;
    }

    /// Codes `bit` with the adaptive model `m`, then updates `m`.
    #[inline]
    pub fn encode_bit(&mut self, m: &mut BitModel, bit: bool) {
        self.record(SymbolKind::Bit, m, bit as i64);
        self.code_bit(m, bit);
    }

    /// [`RangeEncoder::encode_bit`] without recording: the bits inside symbol and integer models.
    #[inline]
    fn code_bit(&mut self, m: &mut BitModel, bit: bool) {
        let bound = (self.range >> PROB_BITS) * m.0 as u32;
        if !bit {
            self.range = bound;
            m.0 += ((PROB_ONE - m.0 as u32) >> MOVE_BITS) as u16;
        } else {
            self.low += bound as u64;
            self.range -= bound;
            m.0 -= m.0 >> MOVE_BITS;
        }
        while self.range < TOP {
            self.range <<= 8;
            self.shift_low();
        }
    }

    /// Codes the low `count` bits of `value` (most significant first) at probability 1/2.
    pub fn encode_direct(&mut self, value: u32, count: u32) {
        for i in (0..count).rev() {
            self.range >>= 1;
            if (value >> i) & 1 == 1 {
                self.low += self.range as u64;
            }
            while self.range < TOP {
                self.range <<= 8;
                self.shift_low();
            }
        }
    }

    /// Flushes and returns the coded bytes.
    pub fn finish(mut self) -> Vec<u8> {
        for _ in 0..5 {
            self.shift_low();
        }
        self.out
    }
}

/// Reads binary decisions from bytes written by [`RangeEncoder`].
pub struct RangeDecoder<'a> {
    data: &'a [u8],
    pos: usize,
    range: u32,
    code: u32,
    overrun: bool,
}

impl<'a> RangeDecoder<'a> {
    pub fn new(data: &'a [u8]) -> Self {
        let mut d = RangeDecoder { data, pos: 0, range: u32::MAX, code: 0, overrun: false };
        for _ in 0..5 {
            d.code = (d.code << 8) | d.next_byte() as u32;
        }
        d
    }

    #[inline]
    fn next_byte(&mut self) -> u8 {
        match self.data.get(self.pos) {
            Some(&b) => {
                self.pos += 1;
                b
            }
            None => {
                self.overrun = true;
                0
            }
        }
    }

    /// True once the decoder has wanted more bytes than it was given.
    pub fn overrun(&self) -> bool {
        self.overrun
    }

    /// Bytes consumed so far.
    pub fn position(&self) -> usize {
        self.pos
    }

    #[inline]
    pub fn decode_bit(&mut self, m: &mut BitModel) -> bool {
        let bound = (self.range >> PROB_BITS) * m.0 as u32;
        let bit = if self.code < bound {
            self.range = bound;
            m.0 += ((PROB_ONE - m.0 as u32) >> MOVE_BITS) as u16;
            false
        } else {
            self.code -= bound;
            self.range -= bound;
            m.0 -= m.0 >> MOVE_BITS;
            true
        };
        while self.range < TOP {
            self.range <<= 8;
            self.code = (self.code << 8) | self.next_byte() as u32;
        }
        bit
    }

    pub fn decode_direct(&mut self, count: u32) -> u32 {
        let mut v = 0u32;
        for _ in 0..count {
            self.range >>= 1;
            let bit = if self.code >= self.range {
                self.code -= self.range;
                1
            } else {
                0
            };
            v = (v << 1) | bit;
            while self.range < TOP {
                self.range <<= 8;
                self.code = (self.code << 8) | self.next_byte() as u32;
            }
        }
        v
    }
}

/// An adaptive model of symbols `0..2^bits` as a binary tree of bit models.
#[derive(Clone, Debug)]
pub struct SymbolModel {
    bits: u32,
    nodes: Vec<BitModel>,
}

impl SymbolModel {
    pub fn new(bits: u32) -> Self {
        assert!((1..=16).contains(&bits));
        SymbolModel { bits, nodes: vec![BitModel::default(); 1 << bits] }
    }

    /// Number of distinct symbols.
    pub fn alphabet(&self) -> u32 {
        1 << self.bits
    }

    pub fn encode(&mut self, enc: &mut RangeEncoder, symbol: u32) {
        enc.record(SymbolKind::Symbol { bits: self.bits }, self, symbol as i64);
        self.code(enc, symbol);
    }

    fn code(&mut self, enc: &mut RangeEncoder, symbol: u32) {
        debug_assert!(symbol < self.alphabet());
        let mut node = 1usize;
        for i in (0..self.bits).rev() {
            let bit = (symbol >> i) & 1 == 1;
            enc.code_bit(&mut self.nodes[node], bit);
            node = (node << 1) | bit as usize;
        }
    }

    pub fn decode(&mut self, dec: &mut RangeDecoder) -> u32 {
        let mut node = 1usize;
        for _ in 0..self.bits {
            let bit = dec.decode_bit(&mut self.nodes[node]);
            node = (node << 1) | bit as usize;
        }
        (node - (1 << self.bits)) as u32
    }
}

/// Adaptive model of unsigned and signed integers (Exp-Golomb with adaptive parts).
///
/// A value `u` is sent as `k` = bit length of `u + 1` (adaptive, a bit tree of 6
/// bits), then the `k - 1` bits below the leading one: the top `ADAPTIVE_BITS` of
/// them with models per `k`, the rest direct.
#[derive(Clone, Debug)]
pub struct IntModel {
    length: SymbolModel,
    mantissa: Vec<BitModel>,
    sign: BitModel,
}

const ADAPTIVE_BITS: u32 = 2;

impl Default for IntModel {
    fn default() -> Self {
        Self::new()
    }
}

impl IntModel {
    pub fn new() -> Self {
        IntModel {
            length: SymbolModel::new(6),
            mantissa: vec![BitModel::default(); 64 << ADAPTIVE_BITS],
            sign: BitModel::default(),
        }
    }

    pub fn encode_unsigned(&mut self, enc: &mut RangeEncoder, u: u32) {
        enc.record(SymbolKind::Unsigned, self, u as i64);
        self.code_unsigned(enc, u);
    }

    fn code_unsigned(&mut self, enc: &mut RangeEncoder, u: u32) {
        let x = u as u64 + 1;
        let k = 64 - x.leading_zeros(); // 1..=33
        self.length.code(enc, k - 1);
        let rest = k - 1;
        let adaptive = rest.min(ADAPTIVE_BITS);
        let mut node = 1usize;
        for i in 0..adaptive {
            let bit = (x >> (rest - 1 - i)) & 1 == 1;
            enc.code_bit(&mut self.mantissa[((k as usize) << ADAPTIVE_BITS) + node], bit);
            node = (node << 1) | bit as usize;
        }
        let direct = rest - adaptive;
        if direct > 0 {
            let low = x & ((1u64 << direct) - 1);
            if direct > 16 {
                enc.encode_direct((low >> 16) as u32, direct - 16);
                enc.encode_direct((low & 0xFFFF) as u32, 16);
            } else {
                enc.encode_direct(low as u32, direct);
            }
        }
    }

    /// Decodes a value; `None` where the coded length is impossible (corrupt input).
    pub fn decode_unsigned(&mut self, dec: &mut RangeDecoder) -> Option<u32> {
        let k = self.length.decode(dec) + 1;
        if k > 33 {
            return None;
        }
        let rest = k - 1;
        let adaptive = rest.min(ADAPTIVE_BITS);
        let mut x: u64 = 1;
        let mut node = 1usize;
        for _ in 0..adaptive {
            let bit = dec.decode_bit(&mut self.mantissa[((k as usize) << ADAPTIVE_BITS) + node]);
            node = (node << 1) | bit as usize;
            x = (x << 1) | bit as u64;
        }
        let direct = rest - adaptive;
        if direct > 0 {
            let low = if direct > 16 {
                let hi = dec.decode_direct(direct - 16) as u64;
                (hi << 16) | dec.decode_direct(16) as u64
            } else {
                dec.decode_direct(direct) as u64
            };
            x = (x << direct) | low;
        }
        u32::try_from(x - 1).ok()
    }

    pub fn encode_signed(&mut self, enc: &mut RangeEncoder, v: i32) {
        enc.record(SymbolKind::Signed, self, v as i64);
        self.code_unsigned(enc, v.unsigned_abs());
        if v != 0 {
            enc.code_bit(&mut self.sign, v < 0);
        }
    }

    pub fn decode_signed(&mut self, dec: &mut RangeDecoder) -> Option<i32> {
        let m = self.decode_unsigned(dec)?;
        if m == 0 {
            return Some(0);
        }
        let neg = dec.decode_bit(&mut self.sign);
        let m = i64::from(m);
        i32::try_from(if neg { -m } else { m }).ok()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lcg(seed: &mut u64) -> u64 {
        *seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        *seed >> 33
    }

    #[test]
    fn bits_symbols_and_integers_round_trip() {
        let mut seed = 7;
        let bits: Vec<bool> = (0..5000).map(|_| lcg(&mut seed) % 10 == 0).collect();
        let syms: Vec<u32> = (0..3000).map(|_| (lcg(&mut seed) % 5) as u32).collect();
        let ints: Vec<i32> = (0..3000)
            .map(|i| match i % 7 {
                0 => i32::MIN + 1,
                1 => i32::MAX,
                _ => (lcg(&mut seed) % 200) as i32 - 100,
            })
            .collect();
        let mut enc = RangeEncoder::new();
        let (mut bm, mut sm, mut im) = (BitModel::default(), SymbolModel::new(3), IntModel::new());
        for &b in &bits {
            enc.encode_bit(&mut bm, b);
        }
        for &s in &syms {
            sm.encode(&mut enc, s);
        }
        for &v in &ints {
            im.encode_signed(&mut enc, v);
        }
        enc.encode_direct(0xABCDE, 20);
        im.encode_unsigned(&mut enc, u32::MAX);
        let bytes = enc.finish();
        // Skewed bits must cost well under one bit each.
        assert!(bytes.len() < 5000 / 8 + 3000 + 3000 * 2);

        let mut dec = RangeDecoder::new(&bytes);
        let (mut bm, mut sm, mut im) = (BitModel::default(), SymbolModel::new(3), IntModel::new());
        for &b in &bits {
            assert_eq!(dec.decode_bit(&mut bm), b);
        }
        for &s in &syms {
            assert_eq!(sm.decode(&mut dec), s);
        }
        for &v in &ints {
            assert_eq!(im.decode_signed(&mut dec), Some(v));
        }
        assert_eq!(dec.decode_direct(20), 0xABCDE);
        assert_eq!(im.decode_unsigned(&mut dec), Some(u32::MAX));
        assert!(!dec.overrun());
        assert!(dec.position() <= bytes.len());
    }

    #[test]
    fn recording_keeps_the_bytes_and_lists_each_model_call() {
        let code = |enc: &mut RangeEncoder| {
            let (mut b0, mut sm, mut im) = ([BitModel::default(); 2], SymbolModel::new(3), IntModel::new());
            for i in 0..50u32 {
                enc.encode_bit(&mut b0[(i % 2) as usize], i % 3 == 0);
                sm.encode(enc, i % 7);
                im.encode_signed(enc, i as i32 - 25);
                im.encode_unsigned(enc, i * 1000);
            }
        };
        let mut plain = RangeEncoder::new();
        code(&mut plain);
        let mut rec = RangeEncoder::recording();
        code(&mut rec);
        let (bytes, r) = rec.finish_recorded();
        assert_eq!(bytes, plain.finish(), "recording must not change the stream");
        let r = r.expect("a recording");
        // Two bit models, one symbol model, one integer model used signed and unsigned; the
        // models' inner bits are not listed.
        assert_eq!(r.contexts, vec![SymbolKind::Bit, SymbolKind::Symbol { bits: 3 }, SymbolKind::Signed, SymbolKind::Unsigned, SymbolKind::Bit]);
        assert_eq!(r.symbols.len(), 200);
        assert_eq!(&r.symbols[..5], &[(0, 1), (1, 0), (2, -25), (3, 0), (4, 0)]);
        assert_eq!(r.symbols[199], (3, 49_000));
        assert!(RangeEncoder::new().finish_recorded().1.is_none());
    }

    #[test]
    fn skewed_bits_compress() {
        let mut enc = RangeEncoder::new();
        let mut m = BitModel::default();
        for i in 0..80_000 {
            enc.encode_bit(&mut m, i % 100 == 0);
        }
        let n = enc.finish().len();
        // Entropy of p=0.01 is 0.081 bits: about 810 bytes; adaptive coding is close.
        assert!(n < 1200, "{n} bytes");
    }

    #[test]
    fn truncated_input_overruns() {
        let mut enc = RangeEncoder::new();
        let mut im = IntModel::new();
        for v in 0..1000 {
            im.encode_signed(&mut enc, v * 37 - 5000);
        }
        let bytes = enc.finish();
        let mut dec = RangeDecoder::new(&bytes[..bytes.len() / 2]);
        let mut im = IntModel::new();
        for _ in 0..1000 {
            let _ = im.decode_signed(&mut dec);
        }
        assert!(dec.overrun());
    }
}
