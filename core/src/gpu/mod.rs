//! The optional GPU path (feature `gpu`): TSDF integration ([`integrate`]) and the
//! Supervoxel-CNN forward ([`network`]) as WGSL compute shaders on a wgpu device.
//!
//! Every device buffer is created at construction (the per-frame images when the image size
//! first grows, as the CPU path's candidate lists); per frame the host only writes into them,
//! submits, and maps the read-back buffers. wgpu's own submission bookkeeping (command
//! encoders, the mapping callback) allocates a fixed number of small blocks per submission.
//! Results agree with the CPU kernels within the tolerances the tests state, not bit for bit:
//! shader compilers may contract `a * b + c` and order reductions differently.

pub mod integrate;
pub mod network;

use crate::error::{Error, Result};
use alloc::string::String;
use alloc::sync::Arc;
use std::sync::Mutex;

/// An opened wgpu device and its queue, shared by both GPU stages.
#[derive(Clone)]
pub struct GpuDevice {
    device: wgpu::Device,
    queue: wgpu::Queue,
    adapter: String,
    limits: wgpu::Limits,
    /// The first validation or out-of-memory error wgpu reported on this device (kept for
    /// good: every later check fails): wgpu reports them to a callback (by default one that
    /// panics), this keeps them for a `Result`.
    errors: Arc<Mutex<Option<String>>>,
}

impl core::fmt::Debug for GpuDevice {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("GpuDevice")
            .field("adapter", &self.adapter)
            .finish()
    }
}

impl GpuDevice {
    /// Opens the adapter wgpu prefers (a discrete GPU before an integrated one before a
    /// software rasteriser) with the adapter's own limits: on Vulkan, else on GL, or on the
    /// backends `WGPU_BACKEND` names (wgpu's variable, e.g. `gl`). `Err` says why none could be
    /// used, for the CPU fallback's message.
    pub fn open() -> core::result::Result<Self, String> {
        let tries = match std::env::var("WGPU_BACKEND") {
            Ok(names) => [Some(wgpu::Backends::from_comma_list(&names)), None],
            // GL second: its EGL start-up logs warnings where Vulkan would have served.
            Err(_) => [Some(wgpu::Backends::VULKAN), Some(wgpu::Backends::GL)],
        };
        let mut why = String::from("no backend tried");
        let mut found = None;
        for backends in tries.into_iter().flatten() {
            let mut desc = wgpu::InstanceDescriptor::new_without_display_handle();
            desc.backends = backends;
            let instance = wgpu::Instance::new(desc);
            let options = wgpu::RequestAdapterOptions {
                power_preference: wgpu::PowerPreference::HighPerformance,
                ..Default::default()
            };
            match pollster::block_on(instance.request_adapter(&options)) {
                Ok(adapter) => {
                    found = Some(adapter);
                    break;
                }
                Err(e) => why = alloc::format!("{e}"),
            }
        }
        let adapter =
            found.ok_or_else(|| alloc::format!("no GPU adapter (Vulkan or GL) found: {why}"))?;
        let info = adapter.get_info();
        let limits = adapter.limits();
        let descriptor = wgpu::DeviceDescriptor {
            label: Some("svseg"),
            required_limits: limits.clone(),
            ..Default::default()
        };
        let (device, queue) = pollster::block_on(adapter.request_device(&descriptor))
            .map_err(|e| alloc::format!("adapter {} refused a device: {e}", info.name))?;
        let errors: Arc<Mutex<Option<String>>> = Arc::default();
        let sink = errors.clone();
        device.on_uncaptured_error(Arc::new(move |e: wgpu::Error| {
            if let Ok(mut first) = sink.lock() {
                first.get_or_insert_with(|| alloc::format!("{e}"));
            }
        }));
        Ok(GpuDevice {
            device,
            queue,
            adapter: alloc::format!("{} ({:?}, {})", info.name, info.backend, info.driver_info),
            limits,
            errors,
        })
    }

    /// The adapter's name, backend and driver, for reports.
    pub fn adapter(&self) -> &str {
        &self.adapter
    }

    /// `Err` once wgpu has reported an error on this device (the message is kept in
    /// [`GpuDevice::last_error`]).
    fn check(&self, what: &'static str) -> Result<()> {
        match self.errors.lock().map(|e| e.is_some()) {
            Ok(false) => Ok(()),
            _ => Err(Error::Gpu(what)),
        }
    }

    /// The first error wgpu reported on this device, if any.
    pub fn last_error(&self) -> Option<String> {
        self.errors.lock().ok().and_then(|e| e.clone())
    }

    /// A storage buffer of `bytes` (rounded up to 4), zeroed, that can also be copied from and
    /// written to.
    fn storage(&self, label: &'static str, bytes: u64) -> Result<wgpu::Buffer> {
        let size = bytes.max(4).next_multiple_of(4);
        if size > self.limits.max_storage_buffer_binding_size {
            return Err(Error::Gpu(
                "a buffer exceeds the adapter's storage binding limit (lower map.max_blocks or \
                 segment.batch)",
            ));
        }
        Ok(self.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some(label),
            size,
            usage: wgpu::BufferUsages::STORAGE
                | wgpu::BufferUsages::COPY_SRC
                | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        }))
    }

    /// A host-mappable buffer the results are copied into.
    fn readback(&self, label: &'static str, bytes: u64) -> wgpu::Buffer {
        self.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some(label),
            size: bytes.max(8).next_multiple_of(8),
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        })
    }

    /// A uniform buffer of `bytes`.
    fn uniform(&self, label: &'static str, bytes: u64) -> wgpu::Buffer {
        self.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some(label),
            size: bytes.next_multiple_of(16),
            usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        })
    }

    /// The compute pipeline of entry point `entry` of WGSL `source`, its bind group layout
    /// derived from the shader.
    fn pipeline(&self, source: &str, entry: &'static str) -> wgpu::ComputePipeline {
        let module = self
            .device
            .create_shader_module(wgpu::ShaderModuleDescriptor {
                label: Some(entry),
                source: wgpu::ShaderSource::Wgsl(source.into()),
            });
        self.device
            .create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                label: Some(entry),
                layout: None,
                module: &module,
                entry_point: Some(entry),
                compilation_options: Default::default(),
                cache: None,
            })
    }

    /// A bind group of `buffers` at bindings 0, 1, ... of group 0 of `pipeline`.
    fn bind(&self, pipeline: &wgpu::ComputePipeline, buffers: &[&wgpu::Buffer]) -> wgpu::BindGroup {
        let entries: alloc::vec::Vec<wgpu::BindGroupEntry<'_>> = buffers
            .iter()
            .enumerate()
            .map(|(i, b)| wgpu::BindGroupEntry {
                binding: i as u32,
                resource: b.as_entire_binding(),
            })
            .collect();
        self.device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: None,
            layout: &pipeline.get_bind_group_layout(0),
            entries: &entries,
        })
    }

    /// Maps the first `bytes` bytes of `buffer` for reading after the last submission, waits,
    /// and hands them to `read`; unmaps the buffer after.
    fn read_back<T>(
        &self,
        buffer: &wgpu::Buffer,
        bytes: u64,
        read: impl FnOnce(&[u8]) -> T,
    ) -> Result<T> {
        let slice = buffer.slice(..bytes.max(8).next_multiple_of(8));
        slice.map_async(wgpu::MapMode::Read, |_| {});
        self.device
            .poll(wgpu::PollType::wait_indefinitely())
            .map_err(|_| Error::Gpu("the device was lost or timed out"))?;
        self.check("a submission failed validation")?;
        let out = {
            let view = slice
                .get_mapped_range()
                .map_err(|_| Error::Gpu("a read-back buffer could not be mapped"))?;
            read(&view)
        };
        buffer.unmap();
        Ok(out)
    }
}

/// Workgroup counts `(x, y)` covering `groups` workgroups within the per-dimension limit; the
/// shaders flatten `y · x_count + x` and skip what is past the end.
fn grid(groups: u32) -> (u32, u32) {
    const MAX: u32 = 65_535;
    let x = groups.clamp(1, MAX);
    (x, groups.div_ceil(x).max(1))
}
