//! The Supervoxel-CNN forward on the device: the weight net and the MLP as tiled dense layers
//! (`dense.wgsl`), the neighbour product between them (`combine.wgsl`). The weights are
//! uploaded once; per batch the inputs go up and the logits come back. The label path's
//! residual and the softmax (n × M values) run on the host, with the CPU path's code.

use super::{grid, GpuDevice};
use crate::error::{Error, Result};
use crate::model::kernels::{PackedDense, PANEL};
use crate::model::Model;
use alloc::vec::Vec;

/// Rows of one dense workgroup (`dense.wgsl`).
const ROWS_PER_GROUP: usize = 64;
const _: () = assert!(
    PANEL == 16,
    "dense.wgsl reads the CPU kernels' panels of 16"
);

/// One dense layer's uniform, weights and bind group.
struct Layer {
    params: wgpu::Buffer,
    bind: wgpu::BindGroup,
    outputs: usize,
    relu: bool,
    /// Rows per supervoxel: K in the weight net, 1 in the MLP.
    rows_per_supervoxel: usize,
    inputs: usize,
}

/// A model's weights on the device and the activations of one batch.
pub struct GpuNetwork {
    gpu: GpuDevice,
    dense: wgpu::ComputePipeline,
    combine: wgpu::ComputePipeline,
    /// The weight net's layers, then the MLP's.
    layers: Vec<Layer>,
    weight_net_layers: usize,
    combine_params: wgpu::Buffer,
    combine_bind: wgpu::BindGroup,
    displacements: wgpu::Buffer,
    features: wgpu::Buffer,
    logits: wgpu::Buffer,
    readback: wgpu::Buffer,
    max_batch: usize,
}

impl GpuNetwork {
    /// Uploads `model`'s layers and sizes every activation for batches of up to `max_batch`
    /// supervoxels. `Err` when a buffer or a dispatch exceeds the adapter's limits.
    pub fn new(gpu: &GpuDevice, model: &Model, max_batch: usize) -> Result<Self> {
        let arch = model.architecture();
        let (k, f, c, m) = (
            arch.k(),
            arch.features(),
            arch.weight_channels(),
            arch.classes(),
        );
        let rows = (max_batch * k).div_ceil(ROWS_PER_GROUP) as u64;
        if rows > u64::from(gpu.limits.max_compute_workgroups_per_dimension) {
            return Err(Error::Gpu(
                "segment.batch × K exceeds the adapter's dispatch limit",
            ));
        }
        let floats = |n: usize| (n * 4) as u64;
        let wn_width = arch.max_weight_net_width();
        let mlp_width = arch.max_mlp_width();
        let activations = [
            gpu.storage("weight net a", floats(max_batch * k * wn_width))?,
            gpu.storage("weight net b", floats(max_batch * k * wn_width))?,
        ];
        let hidden = [
            gpu.storage("mlp a", floats(max_batch * mlp_width))?,
            gpu.storage("mlp b", floats(max_batch * mlp_width))?,
        ];
        let displacements = gpu.storage("displacements", floats(max_batch * k * 3))?;
        let features = gpu.storage("features", floats(max_batch * k * f))?;
        let block = gpu.storage("block", floats(max_batch * f * c))?;
        let logits = gpu.storage("logits", floats(max_batch * m))?;
        let normalisation = gpu.storage("normalisation", floats(2 * f))?;
        let (mean, std) = model.normalisation();
        gpu.queue
            .write_buffer(&normalisation, 0, bytemuck::cast_slice(mean));
        gpu.queue
            .write_buffer(&normalisation, floats(f), bytemuck::cast_slice(std));

        let dense = gpu.pipeline(include_str!("dense.wgsl"), "dense");
        let combine = gpu.pipeline(include_str!("combine.wgsl"), "combine");
        let (weight_net, mlp) = model.layers();
        let mut layers = Vec::new();
        // Weight net: displacements → a → b → a ...; the MLP: block → a → b ..., the last
        // layer (the classifier, linear) into `logits`.
        let mut input = &displacements;
        for (i, l) in weight_net.iter().enumerate() {
            let output = &activations[i % 2];
            layers.push(layer(gpu, &dense, l, true, k, input, output)?);
            input = output;
        }
        let weights_out = input;
        let combine_params = gpu.uniform("combine sizes", 32);
        let combine_bind = gpu.bind(
            &combine,
            &[
                &combine_params,
                &features,
                weights_out,
                &normalisation,
                &block,
            ],
        );
        let mut input = &block;
        for (i, l) in mlp.iter().enumerate() {
            let last = i + 1 == mlp.len();
            let output = if last { &logits } else { &hidden[i % 2] };
            layers.push(layer(gpu, &dense, l, !last, 1, input, output)?);
            input = output;
        }
        gpu.check("uploading the network")?;
        Ok(GpuNetwork {
            readback: gpu.readback("logits read-back", floats(max_batch * m)),
            gpu: gpu.clone(),
            dense,
            combine,
            weight_net_layers: weight_net.len(),
            layers,
            combine_params,
            combine_bind,
            displacements,
            features,
            logits,
            max_batch,
        })
    }

    /// Class probabilities of a batch, as [`Model::forward`] gives them (same inputs, same
    /// checks, same typed errors), within the tolerance the tests state.
    pub fn forward(
        &mut self,
        model: &Model,
        displacements_m: &[f32],
        features: &[f32],
        probabilities: &mut [f32],
    ) -> Result<()> {
        let n = model.check_batch(self.max_batch, displacements_m, features, probabilities)?;
        let arch = model.architecture();
        let (k, f, c) = (arch.k(), arch.features(), arch.weight_channels());
        let q = &self.gpu.queue;
        q.write_buffer(
            &self.displacements,
            0,
            bytemuck::cast_slice(displacements_m),
        );
        q.write_buffer(&self.features, 0, bytemuck::cast_slice(features));
        let fc_groups = (n * f * c).div_ceil(64) as u32;
        let (cx, cy) = grid(fc_groups);
        let sizes = [n as u32, k as u32, f as u32, c as u32, cx, 0, 0, 0];
        q.write_buffer(&self.combine_params, 0, bytemuck::cast_slice(&sizes));
        for l in &self.layers {
            let rows = (n * l.rows_per_supervoxel) as u32;
            let params = [rows, l.inputs as u32, l.outputs as u32, u32::from(l.relu)];
            q.write_buffer(&l.params, 0, bytemuck::cast_slice(&params));
        }
        let mut encoder = self.gpu.device.create_command_encoder(&Default::default());
        {
            let mut pass = encoder.begin_compute_pass(&Default::default());
            let (weight_net, mlp) = self.layers.split_at(self.weight_net_layers);
            let dispatch = |pass: &mut wgpu::ComputePass<'_>, l: &Layer| {
                pass.set_pipeline(&self.dense);
                pass.set_bind_group(0, &l.bind, &[]);
                let rows = n * l.rows_per_supervoxel;
                pass.dispatch_workgroups(
                    rows.div_ceil(ROWS_PER_GROUP) as u32,
                    l.outputs.div_ceil(PANEL) as u32,
                    1,
                );
            };
            weight_net.iter().for_each(|l| dispatch(&mut pass, l));
            pass.set_pipeline(&self.combine);
            pass.set_bind_group(0, &self.combine_bind, &[]);
            pass.dispatch_workgroups(cx, cy, 1);
            mlp.iter().for_each(|l| dispatch(&mut pass, l));
        }
        let bytes = (probabilities.len() * 4) as u64;
        encoder.copy_buffer_to_buffer(&self.logits, 0, &self.readback, 0, bytes);
        self.gpu.queue.submit([encoder.finish()]);
        self.gpu.read_back(&self.readback, bytes, |mapped| {
            let logits: &[f32] = bytemuck::try_cast_slice(&mapped[..probabilities.len() * 4])
                .map_err(|_| Error::Gpu("read-back buffer is not word aligned"))?;
            probabilities.copy_from_slice(logits);
            Ok::<(), Error>(())
        })??;
        model.finish_probabilities(features, probabilities);
        Ok(())
    }
}

/// Uploads `dense` and binds it between `input` and `output`.
fn layer(
    gpu: &GpuDevice,
    pipeline: &wgpu::ComputePipeline,
    dense: &PackedDense,
    relu: bool,
    rows_per_supervoxel: usize,
    input: &wgpu::Buffer,
    output: &wgpu::Buffer,
) -> Result<Layer> {
    let (panels, bias) = dense.packed();
    let weights = gpu.storage("dense weights", (panels.len() * 4) as u64)?;
    let bias_buffer = gpu.storage("dense bias", (bias.len() * 4) as u64)?;
    gpu.queue
        .write_buffer(&weights, 0, bytemuck::cast_slice(panels));
    gpu.queue
        .write_buffer(&bias_buffer, 0, bytemuck::cast_slice(bias));
    let params = gpu.uniform("dense layer", 16);
    let bind = gpu.bind(pipeline, &[&params, input, &weights, &bias_buffer, output]);
    Ok(Layer {
        params,
        bind,
        outputs: dense.outputs(),
        inputs: dense.inputs(),
        relu,
        rows_per_supervoxel,
    })
}
