//! NumPy's `.npz`: a zip archive (stored, not compressed) of `.npy` arrays,
//! which `numpy.load` reads. Only what the covariance writes: little-endian
//! f64 arrays of any shape, and unicode strings.

use crate::error::Result;
use std::path::Path;

/// One array of an archive.
pub enum NpyArray<'a> {
    /// Row-major values of the given shape (`[]`: a scalar).
    F64(Vec<usize>, &'a [f64]),
    /// A 1-D array of strings (`<U` of the longest).
    Strings(Vec<String>),
}

/// Writes `arrays` as `name.npy` members of an `.npz` at `path`, atomically.
pub fn write_npz(path: &Path, arrays: &[(&str, NpyArray<'_>)]) -> Result<()> {
    let mut zip = Vec::new();
    let mut central = Vec::new();
    for (name, array) in arrays {
        let data = npy(array);
        let file = format!("{name}.npy");
        let crc = crc32(&data);
        let offset = zip.len() as u32;
        // Local file header: stored (method 0), no data descriptor.
        zip.extend_from_slice(&0x0403_4b50u32.to_le_bytes());
        header(&mut zip, crc, data.len() as u32, file.len() as u16);
        zip.extend_from_slice(file.as_bytes());
        zip.extend_from_slice(&data);
        central.extend_from_slice(&0x0201_4b50u32.to_le_bytes());
        central.extend_from_slice(&20u16.to_le_bytes()); // made by
        header(&mut central, crc, data.len() as u32, file.len() as u16);
        central.extend_from_slice(&0u16.to_le_bytes()); // comment length
        central.extend_from_slice(&0u16.to_le_bytes()); // disk
        central.extend_from_slice(&0u16.to_le_bytes()); // internal attributes
        central.extend_from_slice(&0u32.to_le_bytes()); // external attributes
        central.extend_from_slice(&offset.to_le_bytes());
        central.extend_from_slice(file.as_bytes());
    }
    let start = zip.len() as u32;
    zip.extend_from_slice(&central);
    zip.extend_from_slice(&0x0605_4b50u32.to_le_bytes());
    zip.extend_from_slice(&[0, 0, 0, 0]); // disk numbers
    let n = arrays.len() as u16;
    zip.extend_from_slice(&n.to_le_bytes());
    zip.extend_from_slice(&n.to_le_bytes());
    zip.extend_from_slice(&(central.len() as u32).to_le_bytes());
    zip.extend_from_slice(&start.to_le_bytes());
    zip.extend_from_slice(&0u16.to_le_bytes());
    super::write_atomic(path, &zip)
}

/// The part of a local and a central header from "version needed" to the
/// extra field's length.
fn header(out: &mut Vec<u8>, crc: u32, size: u32, name_len: u16) {
    out.extend_from_slice(&20u16.to_le_bytes()); // version needed
    out.extend_from_slice(&0u16.to_le_bytes()); // flags
    out.extend_from_slice(&0u16.to_le_bytes()); // stored
    out.extend_from_slice(&0u16.to_le_bytes()); // time
    out.extend_from_slice(&0x21u16.to_le_bytes()); // date: 1980-01-01
    out.extend_from_slice(&crc.to_le_bytes());
    out.extend_from_slice(&size.to_le_bytes());
    out.extend_from_slice(&size.to_le_bytes());
    out.extend_from_slice(&name_len.to_le_bytes());
    out.extend_from_slice(&0u16.to_le_bytes()); // extra length
}

/// An `.npy` (format 1.0): magic, header dict padded to 64 bytes, data.
fn npy(array: &NpyArray<'_>) -> Vec<u8> {
    let (descr, shape, body) = match array {
        NpyArray::F64(shape, values) => {
            debug_assert_eq!(shape.iter().product::<usize>(), values.len());
            let body: Vec<u8> = values.iter().flat_map(|v| v.to_le_bytes()).collect();
            ("<f8".to_string(), shape.clone(), body)
        }
        NpyArray::Strings(items) => {
            let width = items
                .iter()
                .map(|s| s.chars().count())
                .max()
                .unwrap_or(0)
                .max(1);
            let mut body = Vec::with_capacity(items.len() * width * 4);
            for s in items {
                let mut n = 0;
                for c in s.chars() {
                    body.extend_from_slice(&(c as u32).to_le_bytes());
                    n += 1;
                }
                body.resize(body.len() + 4 * (width - n), 0);
            }
            (format!("<U{width}"), vec![items.len()], body)
        }
    };
    let shape = match shape.len() {
        0 => "()".to_string(),
        1 => format!("({},)", shape[0]),
        _ => format!(
            "({})",
            shape
                .iter()
                .map(|d| d.to_string())
                .collect::<Vec<_>>()
                .join(", ")
        ),
    };
    let mut dict = format!("{{'descr': '{descr}', 'fortran_order': False, 'shape': {shape}, }}");
    // magic (6) + version (2) + length (2) + dict + '\n', a multiple of 64.
    while (10 + dict.len() + 1) % 64 != 0 {
        dict.push(' ');
    }
    dict.push('\n');
    let mut out = b"\x93NUMPY\x01\x00".to_vec();
    out.extend_from_slice(&(dict.len() as u16).to_le_bytes());
    out.extend_from_slice(dict.as_bytes());
    out.extend_from_slice(&body);
    out
}

/// CRC-32 (IEEE 802.3, as zip uses).
fn crc32(data: &[u8]) -> u32 {
    let mut table = [0u32; 256];
    for (i, t) in table.iter_mut().enumerate() {
        let mut c = i as u32;
        for _ in 0..8 {
            c = if c & 1 != 0 {
                0xEDB8_8320 ^ (c >> 1)
            } else {
                c >> 1
            };
        }
        *t = c;
    }
    let mut crc = !0u32;
    for &b in data {
        crc = table[((crc ^ b as u32) & 0xFF) as usize] ^ (crc >> 8);
    }
    !crc
}

#[cfg(test)]
mod tests {
    #[test]
    fn crc32_of_the_check_string() {
        assert_eq!(super::crc32(b"123456789"), 0xCBF4_3926);
    }
}
