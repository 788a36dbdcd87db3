//! Adapter selection and the device: the one place that talks to `wgpu::Instance`.

use std::collections::HashMap;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};

use crate::error::{Error, Result};

/// Environment variable: pick the first adapter whose name contains this (case-insensitive).
pub const ADAPTER_ENV: &str = "HOPGPU_ADAPTER";

/// Optional features that kernels may use when present; everything works without them.
const OPTIONAL_FEATURES: wgpu::Features = wgpu::Features::SHADER_F16
    .union(wgpu::Features::SUBGROUP)
    .union(wgpu::Features::TIMESTAMP_QUERY);

/// A GPU device with its queue, the adapter's limits, and the pipeline cache.
///
/// `Gpu` is `Send + Sync`; share one per process (creating a device is not free).
pub struct Gpu {
    pub(crate) device: wgpu::Device,
    pub(crate) queue: wgpu::Queue,
    info: wgpu::AdapterInfo,
    limits: wgpu::Limits,
    features: wgpu::Features,
    pub(crate) pipelines: Mutex<HashMap<String, Arc<super::pipeline::CachedPipeline>>>,
    pub(crate) modules: Mutex<HashMap<&'static str, Arc<wgpu::ShaderModule>>>,
    submits: AtomicU64,
    /// Errors wgpu reports outside an error scope (validation inside a submit, device loss).
    pub(crate) uncaptured: Arc<Mutex<Vec<String>>>,
}

impl std::fmt::Debug for Gpu {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Gpu")
            .field("adapter", &self.info.name)
            .finish()
    }
}

/// The instance for a compute-only device.
///
/// On Linux, wgpu enables every window-system surface extension the Vulkan loader offers. With
/// `VK_KHR_wayland_surface` or `VK_KHR_xcb_surface` enabled, Mesa's device-select layer (installed
/// with lavapipe) connects to the Wayland and X servers on every adapter enumeration, and
/// libwayland prints `error: XDG_RUNTIME_DIR is invalid or not set in the environment.` on a
/// headless machine. hopgpu never presents to a window, so on Linux the Vulkan instance is
/// created without those extensions; other backends (`WGPU_BACKEND=gl`) take wgpu's own path.
fn compute_instance(desc: wgpu::InstanceDescriptor) -> wgpu::Instance {
    #[cfg(all(unix, not(target_os = "macos"), not(target_os = "android")))]
    if desc.backends.contains(wgpu::Backends::VULKAN) && !desc.backends.contains(wgpu::Backends::GL)
    {
        if let Some(instance) = vulkan_without_window_system(&desc) {
            return instance;
        }
    }
    wgpu::Instance::new(desc)
}

/// A Vulkan-only instance with the window-system surface extensions left out; `None` when the
/// Vulkan loader is missing or refuses (the caller then reports the usual "no adapter" error).
#[cfg(all(unix, not(target_os = "macos"), not(target_os = "android")))]
fn vulkan_without_window_system(desc: &wgpu::InstanceDescriptor) -> Option<wgpu::Instance> {
    use wgpu::hal::vulkan;
    const WINDOW_SYSTEM: [&std::ffi::CStr; 3] = [
        c"VK_KHR_xlib_surface",
        c"VK_KHR_xcb_surface",
        c"VK_KHR_wayland_surface",
    ];
    let hal_desc = wgpu::hal::InstanceDescriptor {
        name: "hopgpu",
        flags: desc.flags,
        memory_budget_thresholds: desc.memory_budget_thresholds,
        backend_options: desc.backend_options.clone(),
        telemetry: None,
        display: None,
    };
    let drop_window_system: Box<vulkan::CreateInstanceCallback> = Box::new(|args| {
        args.extensions.retain(|e| !WINDOW_SYSTEM.contains(e));
    });
    // SAFETY: `init_with_callback` asks that no extension be removed because wgpu assumes that
    // an available extension is enabled. In wgpu-hal 30 the only users of these three are
    // `create_surface_from_{xlib,xcb,wayland}`, and each first checks the instance's enabled
    // list (which is the list after this callback) and returns an error when it is absent;
    // hopgpu creates no surfaces. `from_hal` takes ownership of a valid instance.
    unsafe {
        let hal = vulkan::Instance::init_with_callback(&hal_desc, Some(drop_window_system)).ok()?;
        Some(wgpu::Instance::from_hal::<wgpu::hal::api::Vulkan>(hal))
    }
}

impl Gpu {
    /// Opens a device on the best adapter.
    ///
    /// `WGPU_BACKEND` (e.g. `vulkan`, `metal`, `dx12`) restricts the backends, and
    /// `HOPGPU_ADAPTER` picks an adapter by (part of) its name, e.g. `llvmpipe` or `H100`.
    /// The device gets the adapter's own limits, and SHADER_F16 / SUBGROUP / TIMESTAMP_QUERY
    /// where the adapter has them.
    pub fn new() -> Result<Gpu> {
        let name = std::env::var(ADAPTER_ENV).ok().filter(|s| !s.is_empty());
        Self::with_adapter_name(name.as_deref())
    }

    /// Like [`Gpu::new`], choosing the first adapter whose name contains `name` (case-insensitive).
    pub fn with_adapter_name(name: Option<&str>) -> Result<Gpu> {
        Self::with_backends(None, name)
    }

    /// Like [`Gpu::with_adapter_name`], searching only `backends` when given (instead of
    /// `WGPU_BACKEND`, or Vulkan/Metal/DX12 when that is unset).
    pub fn with_backends(backends: Option<wgpu::Backends>, name: Option<&str>) -> Result<Gpu> {
        let mut desc = wgpu::InstanceDescriptor::new_without_display_handle_from_env();
        // Compute needs Vulkan, Metal or DX12; without WGPU_BACKEND, skip probing GL (which
        // only adds noise from EGL/Wayland on headless machines).
        if std::env::var_os("WGPU_BACKEND").is_none() {
            desc.backends = wgpu::Backends::PRIMARY;
        }
        if let Some(b) = backends {
            desc.backends = b;
        }
        let instance = compute_instance(desc);
        let adapters = pollster::block_on(instance.enumerate_adapters(wgpu::Backends::all()));
        let adapter = match name {
            Some(want) => {
                let want_lc = want.to_lowercase();
                let names: Vec<String> = adapters
                    .iter()
                    .map(|a| {
                        let i = a.get_info();
                        format!("{} ({:?})", i.name, i.backend)
                    })
                    .collect();
                adapters
                    .into_iter()
                    .find(|a| a.get_info().name.to_lowercase().contains(&want_lc))
                    .ok_or_else(|| {
                        Error::NoAdapter(format!(
                            "{ADAPTER_ENV}={want} matches none of the adapters found: [{}]",
                            names.join(", ")
                        ))
                    })?
            }
            None => {
                let opts = wgpu::RequestAdapterOptions {
                    power_preference: wgpu::PowerPreference::HighPerformance,
                    force_fallback_adapter: false,
                    compatible_surface: None,
                    apply_limit_buckets: false,
                };
                match pollster::block_on(instance.request_adapter(&opts)) {
                    Ok(a) => a,
                    Err(e) => {
                        return Err(Error::NoAdapter(format!(
                            "{e}. On Linux without a GPU, install the Vulkan CPU driver \
                             (Debian/Ubuntu: `apt-get install mesa-vulkan-drivers`) so that \
                             lavapipe is available; WGPU_BACKEND={} restricts the backends searched",
                            std::env::var("WGPU_BACKEND").unwrap_or_else(|_| "<unset>".into())
                        )))
                    }
                }
            }
        };
        Self::from_adapter(adapter)
    }

    fn from_adapter(adapter: wgpu::Adapter) -> Result<Gpu> {
        let info = adapter.get_info();
        let limits = adapter.limits();
        let features = adapter.features() & OPTIONAL_FEATURES;
        let desc = wgpu::DeviceDescriptor {
            label: Some("hopgpu"),
            required_features: features,
            required_limits: limits.clone(),
            experimental_features: wgpu::ExperimentalFeatures::disabled(),
            memory_hints: wgpu::MemoryHints::Performance,
            trace: wgpu::Trace::Off,
        };
        let (device, queue) = pollster::block_on(adapter.request_device(&desc))
            .map_err(|e| Error::Device(format!("could not open `{}`: {e}", info.name)))?;
        let uncaptured = Arc::new(Mutex::new(Vec::new()));
        let sink = uncaptured.clone();
        device.on_uncaptured_error(Arc::new(move |e: wgpu::Error| {
            if let Ok(mut v) = sink.lock() {
                v.push(e.to_string());
            }
        }));
        Ok(Gpu {
            device,
            queue,
            info,
            limits,
            features,
            pipelines: Mutex::new(HashMap::new()),
            modules: Mutex::new(HashMap::new()),
            submits: AtomicU64::new(0),
            uncaptured,
        })
    }

    /// The adapter's name, e.g. `llvmpipe (LLVM 15.0.6, 256 bits)`.
    pub fn adapter_name(&self) -> &str {
        &self.info.name
    }

    /// The adapter's backend and driver, for reports.
    pub fn adapter_info(&self) -> &wgpu::AdapterInfo {
        &self.info
    }

    /// The limits the device was opened with (the adapter's own).
    pub fn limits(&self) -> &wgpu::Limits {
        &self.limits
    }

    /// The optional features that were enabled.
    pub fn features(&self) -> wgpu::Features {
        self.features
    }

    /// Whether GPU timestamps can be taken (per-dispatch profiling).
    pub fn has_timestamps(&self) -> bool {
        self.features.contains(wgpu::Features::TIMESTAMP_QUERY)
    }

    /// Whether subgroup operations are available to shaders.
    pub fn has_subgroups(&self) -> bool {
        self.features.contains(wgpu::Features::SUBGROUP)
    }

    /// How many command submissions this device has made (all plans and transfers).
    pub fn submit_count(&self) -> u64 {
        self.submits.load(Ordering::Relaxed)
    }

    /// Device memory held by this device's allocator, `(allocated, reserved)` bytes: what
    /// live buffers use, and the memory blocks reserved for them. `None` where the backend
    /// keeps no such report. For leak checks: both stay flat over repeated runs of one plan.
    pub fn memory_report(&self) -> Option<(u64, u64)> {
        self.device
            .generate_allocator_report()
            .map(|r| (r.total_allocated_bytes, r.total_reserved_bytes))
    }

    /// Largest byte size one storage binding may have on this adapter.
    pub fn max_binding_bytes(&self) -> u64 {
        self.limits
            .max_storage_buffer_binding_size
            .min(self.limits.max_buffer_size)
    }

    pub(crate) fn submit(&self, cb: wgpu::CommandBuffer) -> wgpu::SubmissionIndex {
        self.submits.fetch_add(1, Ordering::Relaxed);
        self.queue.submit(std::iter::once(cb))
    }

    /// Blocks until all submitted work is done, then reports any error wgpu raised meanwhile.
    pub(crate) fn wait(&self) -> Result<()> {
        self.device
            .poll(wgpu::PollType::wait_indefinitely())
            .map_err(|e| Error::Device(format!("waiting for the GPU failed: {e}")))?;
        self.take_uncaptured()
    }

    pub(crate) fn take_uncaptured(&self) -> Result<()> {
        let mut errs = self
            .uncaptured
            .lock()
            .map_err(|_| Error::Device("error sink poisoned".into()))?;
        if errs.is_empty() {
            Ok(())
        } else {
            let msg = errs.join("; ");
            errs.clear();
            Err(Error::Device(msg))
        }
    }
}
