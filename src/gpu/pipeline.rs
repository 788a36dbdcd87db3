//! Compute pipelines, created once per (shader family, entry point, override constants) and
//! cached on the [`Gpu`]. Bind group layouts are explicit, from the kernel's declared bindings,
//! so a binding that an entry point happens not to touch never changes the layout.

use std::sync::Arc;

use super::Gpu;
use crate::error::{Error, Result};

/// How a kernel accesses one binding (bindings are numbered 0.. in declaration order, group 0).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Access {
    /// `var<uniform>`: the step's parameter block.
    Uniform,
    /// `var<storage, read>`.
    Read,
    /// `var<storage, read_write>`.
    ReadWrite,
    /// A binding number this entry point does not use (left out of its layout), so that one
    /// shader file can number its globals once for all its entry points.
    Unused,
}

/// One entry point of one shader family, with its binding layout.
#[derive(Clone, Copy, Debug)]
pub struct KernelSpec {
    /// The family name: `shaders/<family>.wgsl`.
    pub family: &'static str,
    /// The WGSL source, embedded at build time.
    pub source: &'static str,
    /// The entry point.
    pub entry: &'static str,
    /// Binding `i` of group 0 is `bindings[i]`.
    pub bindings: &'static [Access],
}

/// A created pipeline with the layout its bind groups must follow.
#[derive(Debug)]
pub struct CachedPipeline {
    pub(crate) pipeline: wgpu::ComputePipeline,
    pub(crate) layout: wgpu::BindGroupLayout,
    /// `family::entry`, used in profiles.
    pub label: String,
}

/// Parses and validates WGSL with naga, without a device. Used by the shader tests and before
/// creating a module, so that errors come with naga's full message. `subgroups` allows
/// subgroup operations (families named `*_subgroup`).
pub fn validate_wgsl(family: &str, source: &str, subgroups: bool) -> Result<naga::Module> {
    let module = naga::front::wgsl::parse_str(source).map_err(|e| Error::Shader {
        family: family.to_string(),
        message: e.emit_to_string(source),
    })?;
    let caps = if subgroups {
        naga::valid::Capabilities::SUBGROUP
    } else {
        naga::valid::Capabilities::default()
    };
    let mut validator = naga::valid::Validator::new(naga::valid::ValidationFlags::all(), caps);
    validator.validate(&module).map_err(|e| Error::Shader {
        family: family.to_string(),
        message: e.emit_to_string(source),
    })?;
    Ok(module)
}

impl Gpu {
    /// The pipeline for `spec` with the given override constants, created on first use.
    pub fn pipeline(
        &self,
        spec: &KernelSpec,
        constants: &[(&str, f64)],
    ) -> Result<Arc<CachedPipeline>> {
        let mut key = format!("{}::{}", spec.family, spec.entry);
        for (k, v) in constants {
            key.push_str(&format!(";{k}={v}"));
        }
        if let Some(p) = self.lock_pipelines()?.get(&key) {
            return Ok(p.clone());
        }
        let module = self.module(spec)?;
        let entries: Vec<wgpu::BindGroupLayoutEntry> = spec
            .bindings
            .iter()
            .enumerate()
            .filter(|(_, a)| **a != Access::Unused)
            .map(|(i, a)| wgpu::BindGroupLayoutEntry {
                binding: i as u32,
                visibility: wgpu::ShaderStages::COMPUTE,
                ty: wgpu::BindingType::Buffer {
                    ty: match a {
                        Access::Uniform => wgpu::BufferBindingType::Uniform,
                        Access::Read => wgpu::BufferBindingType::Storage { read_only: true },
                        Access::ReadWrite | Access::Unused => {
                            wgpu::BufferBindingType::Storage { read_only: false }
                        }
                    },
                    has_dynamic_offset: false,
                    min_binding_size: None,
                },
                count: None,
            })
            .collect();
        let scope = self.device.push_error_scope(wgpu::ErrorFilter::Validation);
        let layout = self
            .device
            .create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
                label: Some(&key),
                entries: &entries,
            });
        let pl = self
            .device
            .create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
                label: Some(&key),
                bind_group_layouts: &[Some(&layout)],
                immediate_size: 0,
            });
        let pipeline = self
            .device
            .create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                label: Some(&key),
                layout: Some(&pl),
                module: &module,
                entry_point: Some(spec.entry),
                compilation_options: wgpu::PipelineCompilationOptions {
                    constants,
                    zero_initialize_workgroup_memory: false,
                },
                cache: None,
            });
        if let Some(e) = pollster::block_on(scope.pop()) {
            return Err(Error::Shader {
                family: spec.family.to_string(),
                message: format!("{}: {e}", spec.entry),
            });
        }
        let cached = Arc::new(CachedPipeline {
            pipeline,
            layout,
            label: format!("{}::{}", spec.family, spec.entry),
        });
        self.lock_pipelines()?.insert(key, cached.clone());
        Ok(cached)
    }

    fn lock_pipelines(
        &self,
    ) -> Result<std::sync::MutexGuard<'_, std::collections::HashMap<String, Arc<CachedPipeline>>>>
    {
        self.pipelines
            .lock()
            .map_err(|_| Error::Device("pipeline cache poisoned".into()))
    }

    fn module(&self, spec: &KernelSpec) -> Result<Arc<wgpu::ShaderModule>> {
        let mut modules = self
            .modules
            .lock()
            .map_err(|_| Error::Device("shader cache poisoned".into()))?;
        if let Some(m) = modules.get(spec.family) {
            return Ok(m.clone());
        }
        validate_wgsl(spec.family, spec.source, self.has_subgroups())?;
        let scope = self.device.push_error_scope(wgpu::ErrorFilter::Validation);
        let m = self
            .device
            .create_shader_module(wgpu::ShaderModuleDescriptor {
                label: Some(spec.family),
                source: wgpu::ShaderSource::Wgsl(spec.source.into()),
            });
        if let Some(e) = pollster::block_on(scope.pop()) {
            return Err(Error::Shader {
                family: spec.family.to_string(),
                message: e.to_string(),
            });
        }
        let m = Arc::new(m);
        modules.insert(spec.family, m.clone());
        Ok(m)
    }
}
