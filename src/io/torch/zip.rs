//! The part of ZIP that `torch.save` writes: stored (uncompressed) entries, found through the
//! central directory, with zip64 records where sizes or offsets pass 4 GiB. Every offset and
//! size comes from the file and is checked against its length; every entry's CRC-32 is checked
//! when it is read.

use std::ops::Range;

use crate::error::{Error, Result};

/// One stored entry: its name and where its bytes lie in the file.
#[derive(Clone, Debug)]
pub(super) struct Entry {
    /// The name as stored (`archive/data.pkl`).
    pub name: String,
    /// The entry's bytes within the file.
    pub data: Range<usize>,
    /// CRC-32 from the central directory.
    crc: u32,
}

/// The entries of a ZIP archive held in `bytes`; `source` names the file in errors.
pub(super) struct Zip<'a> {
    source: &'a str,
    bytes: &'a [u8],
    /// The entries, in central-directory order.
    pub entries: Vec<Entry>,
}

const EOCD: u32 = 0x0605_4b50;
const ZIP64_LOCATOR: u32 = 0x0706_4b50;
const ZIP64_EOCD: u32 = 0x0606_4b50;
const CENTRAL: u32 = 0x0201_4b50;
const LOCAL: u32 = 0x0403_4b50;

fn u16_at(b: &[u8], at: usize) -> Option<u64> {
    b.get(at..at.checked_add(2)?)
        .map(|s| u16::from_le_bytes([s[0], s[1]]) as u64)
}

fn u32_at(b: &[u8], at: usize) -> Option<u64> {
    b.get(at..at.checked_add(4)?)
        .map(|s| u32::from_le_bytes([s[0], s[1], s[2], s[3]]) as u64)
}

fn u64_at(b: &[u8], at: usize) -> Option<u64> {
    let s = b.get(at..at.checked_add(8)?)?;
    let mut a = [0u8; 8];
    a.copy_from_slice(s);
    Some(u64::from_le_bytes(a))
}

impl<'a> Zip<'a> {
    fn err(&self, what: impl std::fmt::Display) -> Error {
        Error::format(self.source, format!("zip archive: {what}"))
    }

    /// Reads the central directory.
    pub fn open(source: &'a str, bytes: &'a [u8]) -> Result<Zip<'a>> {
        let mut z = Zip {
            source,
            bytes,
            entries: Vec::new(),
        };
        let truncated = "no end-of-central-directory record (the file is truncated, or it is not \
                         a zip archive)";
        // The record is 22 bytes plus a comment of at most 65535 bytes, at the very end.
        let lo = bytes.len().saturating_sub(22 + 0xffff);
        let eocd = (lo..bytes.len().saturating_sub(21))
            .rev()
            .find(|&i| u32_at(bytes, i) == Some(EOCD as u64))
            .ok_or_else(|| z.err(truncated))?;
        let field = |o: usize, w: usize| match w {
            2 => u16_at(bytes, eocd + o),
            _ => u32_at(bytes, eocd + o),
        };
        let (mut count, mut cd_size, mut cd_off) = (
            field(10, 2).unwrap_or(0),
            field(12, 4).unwrap_or(0),
            field(16, 4).unwrap_or(0),
        );
        if count == 0xffff || cd_size == 0xffff_ffff || cd_off == 0xffff_ffff {
            let loc = eocd
                .checked_sub(20)
                .filter(|&l| u32_at(bytes, l) == Some(ZIP64_LOCATOR as u64))
                .ok_or_else(|| z.err("zip64 sizes without a zip64 locator (truncated?)"))?;
            let rec = u64_at(bytes, loc + 8)
                .and_then(|r| usize::try_from(r).ok())
                .filter(|&r| u32_at(bytes, r) == Some(ZIP64_EOCD as u64))
                .ok_or_else(|| z.err("the zip64 end-of-central-directory record is missing"))?;
            let f = |o: usize| u64_at(bytes, rec + o);
            match (f(32), f(40), f(48)) {
                (Some(a), Some(b), Some(c)) => (count, cd_size, cd_off) = (a, b, c),
                _ => return Err(z.err("the zip64 end-of-central-directory record is cut short")),
            }
        }
        let cd_end = cd_off
            .checked_add(cd_size)
            .filter(|&e| e <= bytes.len() as u64)
            .ok_or_else(|| {
                z.err(format!(
                    "the central directory ({cd_size} bytes at {cd_off}) runs past the end of \
                     the file ({} bytes): truncated?",
                    bytes.len()
                ))
            })?;
        if count > cd_size / 46 + 1 {
            return Err(z.err(format!(
                "{count} entries cannot fit a central directory of {cd_size} bytes"
            )));
        }
        let mut at = cd_off as usize;
        for i in 0..count {
            let e = z
                .central(&mut at, cd_end as usize)
                .map_err(|m| z.err(format!("central directory entry {i} (at byte {at}): {m}")))?;
            z.entries.push(e);
        }
        Ok(z)
    }

    /// One central-directory record at `*at`, advanced past it.
    fn central(&self, at: &mut usize, end: usize) -> std::result::Result<Entry, String> {
        let b = &self.bytes[..end];
        let a = *at;
        let short = || "cut short".to_string();
        if u32_at(b, a) != Some(CENTRAL as u64) {
            return Err("bad signature".into());
        }
        let flags = u16_at(b, a + 8).ok_or_else(short)?;
        let method = u16_at(b, a + 10).ok_or_else(short)?;
        let crc = u32_at(b, a + 16).ok_or_else(short)? as u32;
        let mut comp = u32_at(b, a + 20).ok_or_else(short)?;
        let mut size = u32_at(b, a + 24).ok_or_else(short)?;
        let name_len = u16_at(b, a + 28).ok_or_else(short)? as usize;
        let extra_len = u16_at(b, a + 30).ok_or_else(short)? as usize;
        let comment_len = u16_at(b, a + 32).ok_or_else(short)? as usize;
        let mut local = u32_at(b, a + 42).ok_or_else(short)?;
        let name_at = a + 46;
        let name = b
            .get(name_at..name_at + name_len)
            .ok_or_else(short)?
            .to_vec();
        let name = String::from_utf8_lossy(&name).into_owned();
        let extra = b
            .get(name_at + name_len..name_at + name_len + extra_len)
            .ok_or_else(|| format!("`{name}`: extra field cut short"))?;
        // The zip64 extra field (id 1) holds, in order, those of the sizes and the offset
        // that the fixed fields mark 0xffffffff.
        let mut x = 0;
        while x + 4 <= extra.len() {
            let id = u16_at(extra, x).unwrap_or(0);
            let len = u16_at(extra, x + 2).unwrap_or(0) as usize;
            let body = extra.get(x + 4..x + 4 + len).unwrap_or(&[]);
            if id == 1 {
                let mut k = 0;
                for v in [&mut size, &mut comp, &mut local] {
                    if *v == 0xffff_ffff {
                        *v = u64_at(body, k)
                            .ok_or_else(|| format!("`{name}`: zip64 extra field cut short"))?;
                        k += 8;
                    }
                }
            }
            x += 4 + len;
        }
        *at = name_at + name_len + extra_len + comment_len;
        if flags & 1 != 0 {
            return Err(format!("`{name}` is encrypted"));
        }
        if method != 0 {
            return Err(format!(
                "`{name}` is compressed (method {method}{}); torch.save writes stored entries \
                 only: load the file in Python and save it again with torch.save",
                if method == 8 { ", deflate" } else { "" }
            ));
        }
        if comp != size {
            return Err(format!(
                "`{name}` is stored but its sizes differ ({comp} and {size} bytes)"
            ));
        }
        // The local header repeats the name and has its own extra field (torch pads there
        // to align the data).
        let l = usize::try_from(local).map_err(|_| format!("`{name}`: bad offset"))?;
        let cut = || format!("`{name}`: local header at byte {l} is past the end (truncated?)");
        if u32_at(self.bytes, l) != Some(LOCAL as u64) {
            return Err(if l >= self.bytes.len() {
                cut()
            } else {
                format!("`{name}`: no local header at byte {l}")
            });
        }
        let n = u16_at(self.bytes, l + 26).ok_or_else(cut)? as usize;
        let e = u16_at(self.bytes, l + 28).ok_or_else(cut)? as usize;
        let start = l + 30 + n + e;
        let stop = usize::try_from(size)
            .ok()
            .and_then(|s| start.checked_add(s))
            .filter(|&s| s <= self.bytes.len())
            .ok_or_else(|| {
                format!(
                    "`{name}`: its {size} bytes at byte {start} run past the end of the file \
                     ({} bytes): truncated?",
                    self.bytes.len()
                )
            })?;
        Ok(Entry {
            name,
            data: start..stop,
            crc,
        })
    }

    /// The entry called `name`, if any.
    pub fn find(&self, name: &str) -> Option<&Entry> {
        self.entries.iter().find(|e| e.name == name)
    }

    /// An entry's bytes, their CRC-32 checked.
    pub fn read(&self, e: &Entry) -> Result<&'a [u8]> {
        let data = &self.bytes[e.data.clone()];
        let got = crc32(data);
        if got != e.crc {
            return Err(self.err(format!(
                "`{}` is corrupt: CRC-32 {got:08x}, the directory says {:08x}",
                e.name, e.crc
            )));
        }
        Ok(data)
    }
}

/// CRC-32 (IEEE, as ZIP uses), slicing by 8.
pub(super) fn crc32(data: &[u8]) -> u32 {
    static TABLES: std::sync::OnceLock<Box<[[u32; 256]; 8]>> = std::sync::OnceLock::new();
    let t = TABLES.get_or_init(|| {
        let mut t = Box::new([[0u32; 256]; 8]);
        for i in 0..256u32 {
            let mut c = i;
            for _ in 0..8 {
                c = if c & 1 != 0 {
                    0xedb8_8320 ^ (c >> 1)
                } else {
                    c >> 1
                };
            }
            t[0][i as usize] = c;
        }
        for i in 0..256 {
            for k in 1..8 {
                let p = t[k - 1][i];
                t[k][i] = (p >> 8) ^ t[0][(p & 0xff) as usize];
            }
        }
        t
    });
    let mut c = !0u32;
    let mut chunks = data.chunks_exact(8);
    for ch in &mut chunks {
        let lo = c ^ u32::from_le_bytes([ch[0], ch[1], ch[2], ch[3]]);
        let hi = u32::from_le_bytes([ch[4], ch[5], ch[6], ch[7]]);
        c = t[7][(lo & 0xff) as usize]
            ^ t[6][((lo >> 8) & 0xff) as usize]
            ^ t[5][((lo >> 16) & 0xff) as usize]
            ^ t[4][(lo >> 24) as usize]
            ^ t[3][(hi & 0xff) as usize]
            ^ t[2][((hi >> 8) & 0xff) as usize]
            ^ t[1][((hi >> 16) & 0xff) as usize]
            ^ t[0][(hi >> 24) as usize];
    }
    for &b in chunks.remainder() {
        c = t[0][((c ^ b as u32) & 0xff) as usize] ^ (c >> 8);
    }
    !c
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn torch_crc32_matches_the_standard_check_value() {
        assert_eq!(crc32(b"123456789"), 0xcbf4_3926);
        assert_eq!(crc32(b""), 0);
        let long: Vec<u8> = (0..1000u32).map(|i| (i * 7 + 3) as u8).collect();
        // Byte-at-a-time reference.
        let mut c = !0u32;
        for &b in &long {
            c ^= b as u32;
            for _ in 0..8 {
                c = if c & 1 != 0 {
                    0xedb8_8320 ^ (c >> 1)
                } else {
                    c >> 1
                };
            }
        }
        assert_eq!(crc32(&long), !c);
    }
}
