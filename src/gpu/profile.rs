//! Optional per-dispatch GPU timestamps (`HOPGPU_PROFILE=1`, adapters with TIMESTAMP_QUERY).

use super::Gpu;
use crate::error::Result;

/// Environment variable that turns per-dispatch timing on.
pub const PROFILE_ENV: &str = "HOPGPU_PROFILE";

/// wgpu caps a query set at 4096 queries: two per timed dispatch.
const MAX_TIMED: usize = 2048;

/// Whether the user asked for profiling.
pub fn requested() -> bool {
    std::env::var(PROFILE_ENV)
        .map(|v| v == "1")
        .unwrap_or(false)
}

/// Time per kernel of one run.
#[derive(Clone, Debug, Default)]
pub struct Profile {
    /// (kernel `family::entry`, dispatches, total milliseconds), slowest first.
    pub rows: Vec<(String, usize, f64)>,
    /// Dispatches not timed (beyond the query-set cap).
    pub untimed: usize,
}

impl Profile {
    /// Total GPU milliseconds over all timed dispatches.
    pub fn total_ms(&self) -> f64 {
        self.rows.iter().map(|r| r.2).sum()
    }

    /// A printable table: kernel, count, ms, share.
    pub fn table(&self) -> String {
        let total = self.total_ms().max(1e-12);
        let mut s = format!("{:<40} {:>6} {:>10} {:>6}\n", "kernel", "count", "ms", "%");
        for (k, n, ms) in &self.rows {
            s.push_str(&format!(
                "{k:<40} {n:>6} {ms:>10.3} {:>6.1}\n",
                100.0 * ms / total
            ));
        }
        s.push_str(&format!(
            "{:<40} {:>6} {:>10.3}\n",
            "total",
            "",
            self.total_ms()
        ));
        if self.untimed > 0 {
            s.push_str(&format!(
                "({} dispatches beyond the timestamp cap were not timed)\n",
                self.untimed
            ));
        }
        s
    }
}

#[derive(Debug)]
pub(crate) struct Profiler {
    queries: wgpu::QuerySet,
    resolve: wgpu::Buffer,
    readback: wgpu::Buffer,
    timed: usize,
    total: usize,
}

impl Profiler {
    pub(crate) fn new(gpu: &Gpu, dispatches: usize) -> Result<Profiler> {
        let timed = dispatches.clamp(1, MAX_TIMED);
        let count = (2 * timed) as u32;
        let queries = gpu.device.create_query_set(&wgpu::QuerySetDescriptor {
            label: Some("hopgpu profile"),
            ty: wgpu::QueryType::Timestamp,
            count,
        });
        let bytes = count as u64 * 8;
        let resolve = gpu.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("profile resolve"),
            size: bytes,
            usage: wgpu::BufferUsages::QUERY_RESOLVE | wgpu::BufferUsages::COPY_SRC,
            mapped_at_creation: false,
        });
        let readback = gpu.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("profile readback"),
            size: bytes,
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        Ok(Profiler {
            queries,
            resolve,
            readback,
            timed: timed.min(dispatches),
            total: dispatches,
        })
    }

    pub(crate) fn writes(&self, step: usize) -> Option<wgpu::ComputePassTimestampWrites<'_>> {
        (step < self.timed).then(|| wgpu::ComputePassTimestampWrites {
            query_set: &self.queries,
            beginning_of_pass_write_index: Some(2 * step as u32),
            end_of_pass_write_index: Some(2 * step as u32 + 1),
        })
    }

    pub(crate) fn resolve(&self, enc: &mut wgpu::CommandEncoder) {
        if self.timed == 0 {
            return;
        }
        enc.resolve_query_set(&self.queries, 0..(2 * self.timed) as u32, &self.resolve, 0);
        enc.copy_buffer_to_buffer(
            &self.resolve,
            0,
            &self.readback,
            0,
            (16 * self.timed) as u64,
        );
    }

    pub(crate) fn read<'a>(
        &self,
        gpu: &Gpu,
        labels: impl Iterator<Item = &'a str>,
    ) -> Result<Profile> {
        let mut profile = Profile {
            rows: Vec::new(),
            untimed: self.total - self.timed,
        };
        if self.timed == 0 {
            return Ok(profile);
        }
        let raw = gpu.map_read(&self.readback, (16 * self.timed) as u64)?;
        let ticks: &[u64] = bytemuck::cast_slice(&raw);
        let ns_per_tick = gpu.queue.get_timestamp_period() as f64;
        let mut by_kernel: Vec<(String, usize, f64)> = Vec::new();
        for (i, label) in labels.take(self.timed).enumerate() {
            let ms = ticks[2 * i + 1].saturating_sub(ticks[2 * i]) as f64 * ns_per_tick * 1e-6;
            match by_kernel.iter_mut().find(|r| r.0 == label) {
                Some(r) => {
                    r.1 += 1;
                    r.2 += ms;
                }
                None => by_kernel.push((label.to_string(), 1, ms)),
            }
        }
        by_kernel.sort_by(|a, b| b.2.total_cmp(&a.2));
        profile.rows = by_kernel;
        Ok(profile)
    }
}
