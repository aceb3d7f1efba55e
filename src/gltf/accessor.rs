//! Accessor reading with full bounds checks: all six component types (normalised
//! integers decoded per the glTF spec), every type incl. padded matrix columns,
//! byteStride, byteOffset, sparse substitution, and accessors without a bufferView
//! (zeros). min/max are ignored for reading.

use super::{get_index, Document, GltfError};
use serde_json::Value;

/// The values of one accessor, element-major: `values[e * components + c]`.
#[derive(Clone, Debug, PartialEq)]
pub struct AccessorData<T> {
    /// Number of elements.
    pub count: usize,
    /// Components per element (1 for SCALAR, 3 for VEC3, 16 for MAT4, …).
    pub components: usize,
    /// The decoded values.
    pub values: Vec<T>,
}

/// Largest element count accepted for an accessor whose values are not backed by bytes
/// (no bufferView): keeps a tiny hostile file from allocating gigabytes.
const MAX_ZERO_VALUES: usize = 1 << 27;

/// Decodes one component: (componentType, normalized, bytes) → value or message.
type Converter<T> = dyn Fn(u64, bool, &[u8]) -> Result<T, String>;

struct Header {
    count: usize,
    components: usize,
    component_type: u64,
    normalized: bool,
    view: Option<usize>,
    offset: usize,
    /// Byte offset of each component inside an element (matrix columns are padded to 4).
    comp_offsets: Vec<usize>,
    elem_size: usize,
}

/// Bytes of one component of glTF component type `ct`.
pub(crate) fn component_size(ct: u64) -> Option<usize> {
    match ct {
        5120 | 5121 => Some(1),
        5122 | 5123 => Some(2),
        5125 | 5126 => Some(4),
        _ => None,
    }
}

fn type_shape(t: &str) -> Option<(usize, usize)> {
    // (columns, rows)
    Some(match t {
        "SCALAR" => (1, 1),
        "VEC2" => (1, 2),
        "VEC3" => (1, 3),
        "VEC4" => (1, 4),
        "MAT2" => (2, 2),
        "MAT3" => (3, 3),
        "MAT4" => (4, 4),
        _ => return None,
    })
}

fn header(doc: &Document, i: usize) -> Result<Header, GltfError> {
    let path = format!("accessors[{i}]");
    let accs = doc.list("accessors");
    let a = accs.get(i).ok_or_else(|| doc.err("", format!("accessor {i} out of range ({} accessors)", accs.len())))?;
    let ct = a.get("componentType").and_then(Value::as_u64).ok_or_else(|| doc.err(&path, "componentType missing"))?;
    let csize = component_size(ct).ok_or_else(|| doc.err(&path, format!("unknown componentType {ct}")))?;
    let ty = a.get("type").and_then(Value::as_str).ok_or_else(|| doc.err(&path, "type missing"))?;
    let (cols, rows) = type_shape(ty).ok_or_else(|| doc.err(&path, format!("unknown type {ty:?}")))?;
    let count = get_index(a, "count", &doc.name, &path)?.ok_or_else(|| doc.err(&path, "count missing"))?;
    let view = get_index(a, "bufferView", &doc.name, &path)?;
    let offset = get_index(a, "byteOffset", &doc.name, &path)?.unwrap_or(0);
    let normalized = a.get("normalized").and_then(Value::as_bool).unwrap_or(false);
    let col_bytes = rows * csize;
    let col_stride = if cols > 1 { col_bytes.div_ceil(4) * 4 } else { col_bytes };
    let comp_offsets = (0..cols).flat_map(|c| (0..rows).map(move |r| c * col_stride + r * csize)).collect();
    Ok(Header { count, components: cols * rows, component_type: ct, normalized, view, offset, comp_offsets, elem_size: cols * col_stride })
}

/// Reads component bytes through `conv`; shared by the f32 and u32 readers.
fn read_with<T: Copy>(
    doc: &Document,
    i: usize,
    zero: T,
    conv: &Converter<T>,
) -> Result<AccessorData<T>, GltfError> {
    let path = format!("accessors[{i}]");
    let h = header(doc, i)?;
    let csize = component_size(h.component_type).unwrap_or(4);
    let n = h.count.checked_mul(h.components).ok_or_else(|| doc.err(&path, "count overflows"))?;
    let mut values = match h.view {
        Some(v) => {
            let (buffer, range) = doc.buffer_view_range(v).map_err(|e| e.within(&path))?;
            let view_len = range.len();
            let view = &doc.list("bufferViews")[v];
            let stride = match get_index(view, "byteStride", &doc.name, &format!("bufferViews[{v}]"))? {
                Some(s) if s < h.elem_size => {
                    return Err(doc.err(&path, format!("byteStride {s} of bufferViews[{v}] is smaller than the element ({} bytes)", h.elem_size)))
                }
                Some(s) => s,
                None => h.elem_size,
            };
            let mut bytes = std::borrow::Cow::Borrowed(&[][..]);
            if h.count > 0 {
                let end = (h.count as u128 - 1) * stride as u128 + h.elem_size as u128 + h.offset as u128;
                if end > view_len as u128 {
                    return Err(doc.err(&path, format!("reads bytes {}..{end} past the end of bufferViews[{v}] ({view_len} bytes)", h.offset)));
                }
                // The accessor's own bytes only (the view may hold others).
                bytes = doc.buffer_bytes(buffer, range.start + h.offset..range.start + end as usize, v).map_err(|e| e.within(&path))?;
            }
            let mut out = Vec::with_capacity(n);
            for e in 0..h.count {
                let base = e * stride;
                for &co in &h.comp_offsets {
                    let s = &bytes[base + co..base + co + csize];
                    out.push(conv(h.component_type, h.normalized, s).map_err(|m| doc.err(&path, m))?);
                }
            }
            out
        }
        None => {
            if n > MAX_ZERO_VALUES {
                return Err(doc.err(&path, format!("count {} too large for an accessor without bufferView", h.count)));
            }
            vec![zero; n]
        }
    };
    let a = &doc.list("accessors")[i];
    if let Some(sp) = a.get("sparse") {
        let sp_path = format!("{path}.sparse");
        let scount = get_index(sp, "count", &doc.name, &sp_path)?.ok_or_else(|| doc.err(&sp_path, "count missing"))?;
        if scount > h.count {
            return Err(doc.err(&sp_path, format!("count {scount} exceeds the accessor count {}", h.count)));
        }
        let idx = sp.get("indices").ok_or_else(|| doc.err(&sp_path, "indices missing"))?;
        let vals = sp.get("values").ok_or_else(|| doc.err(&sp_path, "values missing"))?;
        let ipath = format!("{sp_path}.indices");
        let vpath = format!("{sp_path}.values");
        let iv = get_index(idx, "bufferView", &doc.name, &ipath)?.ok_or_else(|| doc.err(&ipath, "bufferView missing"))?;
        let ioff = get_index(idx, "byteOffset", &doc.name, &ipath)?.unwrap_or(0);
        let ict = idx.get("componentType").and_then(Value::as_u64).unwrap_or(0);
        let isize = match ict {
            5121 => 1,
            5123 => 2,
            5125 => 4,
            _ => return Err(doc.err(&ipath, format!("componentType {ict} is not an unsigned integer type"))),
        };
        let ibytes = doc.buffer_view_bytes(iv).map_err(|e| e.within(&ipath))?;
        let iend = ioff as u128 + scount as u128 * isize as u128;
        if iend > ibytes.len() as u128 {
            return Err(doc.err(&ipath, format!("reads bytes {ioff}..{iend} past the end of bufferViews[{iv}] ({} bytes)", ibytes.len())));
        }
        let vv = get_index(vals, "bufferView", &doc.name, &vpath)?.ok_or_else(|| doc.err(&vpath, "bufferView missing"))?;
        let voff = get_index(vals, "byteOffset", &doc.name, &vpath)?.unwrap_or(0);
        let vbytes = doc.buffer_view_bytes(vv).map_err(|e| e.within(&vpath))?;
        let vend = voff as u128 + scount as u128 * h.elem_size as u128;
        if vend > vbytes.len() as u128 {
            return Err(doc.err(&vpath, format!("reads bytes {voff}..{vend} past the end of bufferViews[{vv}] ({} bytes)", vbytes.len())));
        }
        let mut last: Option<usize> = None;
        for s in 0..scount {
            let b = &ibytes[ioff + s * isize..ioff + (s + 1) * isize];
            let target = match isize {
                1 => b[0] as usize,
                2 => u16::from_le_bytes([b[0], b[1]]) as usize,
                _ => u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as usize,
            };
            if target >= h.count {
                return Err(doc.err(&ipath, format!("index {target} out of range ({} elements)", h.count)));
            }
            if last.is_some_and(|l| target <= l) {
                return Err(doc.err(&ipath, "indices must strictly increase"));
            }
            last = Some(target);
            let base = voff + s * h.elem_size;
            for (c, &co) in h.comp_offsets.iter().enumerate() {
                let bytes = &vbytes[base + co..base + co + csize];
                values[target * h.components + c] = conv(h.component_type, h.normalized, bytes).map_err(|m| doc.err(&vpath, m))?;
            }
        }
    }
    Ok(AccessorData { count: h.count, components: h.components, values })
}

fn conv_f32(ct: u64, normalized: bool, b: &[u8]) -> Result<f32, String> {
    Ok(match (ct, normalized) {
        (5126, _) => f32::from_le_bytes([b[0], b[1], b[2], b[3]]),
        (5120, true) => (b[0] as i8 as f32 / 127.0).max(-1.0),
        (5121, true) => b[0] as f32 / 255.0,
        (5122, true) => (i16::from_le_bytes([b[0], b[1]]) as f32 / 32767.0).max(-1.0),
        (5123, true) => u16::from_le_bytes([b[0], b[1]]) as f32 / 65535.0,
        (5125, true) => (u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64 / 4_294_967_295.0) as f32,
        (5120, false) => b[0] as i8 as f32,
        (5121, false) => b[0] as f32,
        (5122, false) => i16::from_le_bytes([b[0], b[1]]) as f32,
        (5123, false) => u16::from_le_bytes([b[0], b[1]]) as f32,
        (5125, false) => u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f32,
        _ => return Err(format!("unknown componentType {ct}")),
    })
}

fn conv_u32(ct: u64, _normalized: bool, b: &[u8]) -> Result<u32, String> {
    match ct {
        5121 => Ok(b[0] as u32),
        5123 => Ok(u16::from_le_bytes([b[0], b[1]]) as u32),
        5125 => Ok(u32::from_le_bytes([b[0], b[1], b[2], b[3]])),
        _ => Err(format!("unsigned integer componentType (5121, 5123, 5125) required, found {ct}")),
    }
}

/// Reads accessor `index` as f32 (normalised integers decoded, plain integers converted).
pub fn read_accessor_f32(doc: &Document, index: usize) -> Result<AccessorData<f32>, GltfError> {
    read_with(doc, index, 0.0f32, &conv_f32)
}

/// Reads accessor `index` as unsigned integers (indices, joints).
pub fn read_accessor_u32(doc: &Document, index: usize) -> Result<AccessorData<u32>, GltfError> {
    read_with(doc, index, 0u32, &conv_u32)
}

/// Reads accessor `index` component by component as raw little-endian bytes (the first
/// component-size bytes of each entry; stride, offset and sparse applied), for callers that
/// move elements without converting them (vertex reordering).
pub(crate) fn read_accessor_raw(doc: &Document, index: usize) -> Result<AccessorData<[u8; 4]>, GltfError> {
    read_with(doc, index, [0u8; 4], &|_, _, b: &[u8]| {
        let mut o = [0u8; 4];
        o[..b.len()].copy_from_slice(b);
        Ok(o)
    })
}

/// Reads a float accessor, requiring `components` per element and finite values.
pub(crate) fn read_finite(doc: &Document, index: usize, components: usize, path: &str) -> Result<AccessorData<f32>, GltfError> {
    let a = read_accessor_f32(doc, index).map_err(|e| e.within(path))?;
    if a.components != components {
        return Err(doc.err(path, format!("accessors[{index}]: {components} components per element required, found {}", a.components)));
    }
    if let Some(k) = a.values.iter().position(|x| !x.is_finite()) {
        return Err(doc.err(
            path,
            format!("accessors[{index}]: element {} component {} is not finite ({})", k / components, k % components, a.values[k]),
        ));
    }
    Ok(a)
}
