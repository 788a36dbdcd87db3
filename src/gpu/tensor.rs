//! Device tensors: a storage buffer with a name, a shape and a storage dtype.
//!
//! Compute is always f32. Weights may be *stored* as f16 or bf16: two halves packed per 32-bit
//! word, element `i` in word `i / 2`, the even element in the low half. Kernels that accept
//! half-precision weights unpack them in the shader (`unpack2x16float` for f16, a 16-bit shift
//! for bf16), so no extension is needed.

use std::sync::Arc;

use wgpu::util::DeviceExt;

use super::Gpu;
use crate::error::{Error, Result};

/// How a tensor's elements are stored in its buffer.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum DType {
    /// 32-bit float.
    F32,
    /// IEEE 754 half precision, two per 32-bit word.
    F16,
    /// bfloat16 (the top 16 bits of an f32), two per 32-bit word.
    BF16,
}

impl DType {
    /// Bytes per element.
    pub fn size(self) -> usize {
        match self {
            DType::F32 => 4,
            DType::F16 | DType::BF16 => 2,
        }
    }

    /// The code shaders use for it (`W_DTYPE` override constants): 0 f32, 1 f16, 2 bf16.
    pub fn shader_code(self) -> u32 {
        match self {
            DType::F32 => 0,
            DType::F16 => 1,
            DType::BF16 => 2,
        }
    }

    /// Bytes a buffer needs for `numel` elements: rounded up to whole 32-bit words, and at least
    /// one word (wgpu does not bind empty buffers).
    pub fn buffer_bytes(self, numel: usize) -> u64 {
        let raw = (numel * self.size()) as u64;
        raw.div_ceil(4).max(1) * 4
    }
}

/// A tensor living in a GPU storage buffer.
#[derive(Clone, Debug)]
pub struct Tensor {
    pub(crate) buffer: Arc<wgpu::Buffer>,
    name: Arc<str>,
    shape: Vec<usize>,
    dtype: DType,
}

impl Tensor {
    /// The name given at creation (used in error messages).
    pub fn name(&self) -> &str {
        &self.name
    }
    /// Shape, outermost first.
    pub fn shape(&self) -> &[usize] {
        &self.shape
    }
    /// Storage dtype.
    pub fn dtype(&self) -> DType {
        self.dtype
    }
    /// Number of elements.
    pub fn numel(&self) -> usize {
        self.shape.iter().product()
    }
    /// Size of the buffer in bytes.
    pub fn bytes(&self) -> u64 {
        self.buffer.size()
    }
}

const STORAGE: wgpu::BufferUsages = wgpu::BufferUsages::STORAGE
    .union(wgpu::BufferUsages::COPY_SRC)
    .union(wgpu::BufferUsages::COPY_DST);

impl Gpu {
    /// Fails with [`Error::TooLarge`] when one binding of `bytes` exceeds the adapter's limits.
    pub fn check_binding_size(&self, name: &str, bytes: u64) -> Result<()> {
        let l = self.limits();
        if bytes > l.max_storage_buffer_binding_size {
            return Err(Error::TooLarge {
                tensor: name.to_string(),
                bytes,
                limit: l.max_storage_buffer_binding_size,
                limit_name: "max_storage_buffer_binding_size",
            });
        }
        if bytes > l.max_buffer_size {
            return Err(Error::TooLarge {
                tensor: name.to_string(),
                bytes,
                limit: l.max_buffer_size,
                limit_name: "max_buffer_size",
            });
        }
        Ok(())
    }

    pub(crate) fn create_storage(&self, name: &str, bytes: u64) -> Result<wgpu::Buffer> {
        self.check_binding_size(name, bytes)?;
        Ok(self.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some(name),
            size: bytes,
            usage: STORAGE,
            mapped_at_creation: false,
        }))
    }

    /// A zero-filled f32 tensor.
    pub fn zeros(&self, name: &str, shape: &[usize]) -> Result<Tensor> {
        let numel = shape.iter().product();
        let buffer = self.create_storage(name, DType::F32.buffer_bytes(numel))?;
        Ok(Tensor {
            buffer: Arc::new(buffer),
            name: name.into(),
            shape: shape.to_vec(),
            dtype: DType::F32,
        })
    }

    /// Uploads f32 data.
    pub fn upload(&self, name: &str, shape: &[usize], data: &[f32]) -> Result<Tensor> {
        let numel: usize = shape.iter().product();
        if numel != data.len() {
            return Err(Error::shape(
                format!("tensor `{name}`"),
                format!("{numel} elements for shape {shape:?}"),
                format!("{} elements", data.len()),
            ));
        }
        self.upload_raw(name, shape, DType::F32, bytemuck::cast_slice(data))
    }

    /// Uploads raw little-endian element bytes of the given dtype (f16/bf16: 2 bytes each).
    pub fn upload_raw(
        &self,
        name: &str,
        shape: &[usize],
        dtype: DType,
        bytes: &[u8],
    ) -> Result<Tensor> {
        let numel: usize = shape.iter().product();
        if bytes.len() != numel * dtype.size() {
            return Err(Error::shape(
                format!("tensor `{name}` ({dtype:?})"),
                format!("{} bytes for shape {shape:?}", numel * dtype.size()),
                format!("{} bytes", bytes.len()),
            ));
        }
        let padded_len = dtype.buffer_bytes(numel) as usize;
        self.check_binding_size(name, padded_len as u64)?;
        let buffer = if padded_len == bytes.len() {
            self.device
                .create_buffer_init(&wgpu::util::BufferInitDescriptor {
                    label: Some(name),
                    contents: bytes,
                    usage: STORAGE,
                })
        } else {
            let mut padded = bytes.to_vec();
            padded.resize(padded_len, 0);
            self.device
                .create_buffer_init(&wgpu::util::BufferInitDescriptor {
                    label: Some(name),
                    contents: &padded,
                    usage: STORAGE,
                })
        };
        Ok(Tensor {
            buffer: Arc::new(buffer),
            name: name.into(),
            shape: shape.to_vec(),
            dtype,
        })
    }

    /// Overwrites an f32 tensor's contents (e.g. a plan's input before a run).
    pub fn write(&self, tensor: &Tensor, data: &[f32]) -> Result<()> {
        if tensor.dtype != DType::F32 || tensor.numel() != data.len() {
            return Err(Error::shape(
                format!("write into tensor `{}`", tensor.name),
                format!("{} f32 values", tensor.numel()),
                format!("{} values into {:?} storage", data.len(), tensor.dtype),
            ));
        }
        if !data.is_empty() {
            self.queue
                .write_buffer(&tensor.buffer, 0, bytemuck::cast_slice(data));
        }
        Ok(())
    }

    /// Copies a tensor back to the host as f32 (halves are widened). One submit and a wait.
    pub fn download(&self, tensor: &Tensor) -> Result<Vec<f32>> {
        let bytes = tensor.buffer.size();
        let staging = self.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("hopgpu readback"),
            size: bytes,
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let mut enc = self
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor { label: None });
        enc.copy_buffer_to_buffer(&tensor.buffer, 0, &staging, 0, bytes);
        self.submit(enc.finish());
        let raw = self.map_read(&staging, bytes)?;
        let n = tensor.numel();
        Ok(match tensor.dtype {
            DType::F32 => bytemuck::cast_slice::<u8, f32>(&raw)[..n].to_vec(),
            DType::F16 => raw
                .chunks_exact(2)
                .take(n)
                .map(|c| f16_to_f32(u16::from_le_bytes([c[0], c[1]])))
                .collect(),
            DType::BF16 => raw
                .chunks_exact(2)
                .take(n)
                .map(|c| bf16_to_f32(u16::from_le_bytes([c[0], c[1]])))
                .collect(),
        })
    }

    /// Maps a MAP_READ buffer after the queue drains and copies its bytes out.
    pub(crate) fn map_read(&self, staging: &wgpu::Buffer, bytes: u64) -> Result<Vec<u8>> {
        let (tx, rx) = std::sync::mpsc::channel();
        staging.map_async(wgpu::MapMode::Read, 0..bytes, move |r| {
            let _ = tx.send(r);
        });
        self.wait()?;
        rx.recv()
            .map_err(|_| Error::Device("readback callback never ran".into()))?
            .map_err(|e| Error::Device(format!("readback failed: {e}")))?;
        let view = staging
            .get_mapped_range(0..bytes)
            .map_err(|e| Error::Device(format!("readback mapping failed: {e:?}")))?;
        let out = view.to_vec();
        drop(view);
        staging.unmap();
        Ok(out)
    }
}

/// IEEE half → f32 (exact).
pub fn f16_to_f32(h: u16) -> f32 {
    let sign = ((h >> 15) & 1) as u32;
    let exp = ((h >> 10) & 0x1f) as u32;
    let man = (h & 0x3ff) as u32;
    let bits = if exp == 0 {
        if man == 0 {
            sign << 31
        } else {
            // Subnormal: value = man · 2^-24.
            let v = man as f32 * (1.0 / 16_777_216.0);
            return if sign == 1 { -v } else { v };
        }
    } else if exp == 31 {
        (sign << 31) | 0x7f80_0000 | (man << 13)
    } else {
        (sign << 31) | ((exp + 127 - 15) << 23) | (man << 13)
    };
    f32::from_bits(bits)
}

/// bfloat16 → f32 (exact: bf16 is the top half of an f32).
pub fn bf16_to_f32(h: u16) -> f32 {
    f32::from_bits((h as u32) << 16)
}

/// f32 → IEEE half, round to nearest even (for tests and converters).
pub fn f32_to_f16(x: f32) -> u16 {
    let bits = x.to_bits();
    let sign = ((bits >> 16) & 0x8000) as u16;
    let exp = ((bits >> 23) & 0xff) as i32;
    let man = bits & 0x7f_ffff;
    if exp == 255 {
        return sign | 0x7c00 | if man != 0 { 0x200 } else { 0 };
    }
    let e = exp - 127 + 15;
    if e >= 31 {
        return sign | 0x7c00;
    }
    if e <= 0 {
        if e < -10 {
            return sign;
        }
        let m = man | 0x80_0000;
        let shift = (14 - e) as u32;
        let half = 1u32 << (shift - 1);
        let rest = m & ((1 << shift) - 1);
        let mut r = m >> shift;
        if rest > half || (rest == half && (r & 1) == 1) {
            r += 1;
        }
        return sign | r as u16;
    }
    let mut r = ((e as u32) << 10) | (man >> 13);
    let rest = man & 0x1fff;
    if rest > 0x1000 || (rest == 0x1000 && (r & 1) == 1) {
        r += 1;
    }
    sign | r as u16
}

/// f32 → bfloat16, round to nearest even (for tests and converters).
pub fn f32_to_bf16(x: f32) -> u16 {
    let bits = x.to_bits();
    if x.is_nan() {
        return ((bits >> 16) | 0x40) as u16;
    }
    let rounding = 0x7fff + ((bits >> 16) & 1);
    ((bits + rounding) >> 16) as u16
}
