//! A dense layer's backward pass inside the network: its gradients into the shard's
//! `Gradients`, and the gradient of its input where the pass needs it.

use super::super::gemm::{Gemm, View, Write};
use super::super::layers::{DenseStep, weight_gradient};
use super::super::tensors::Tensors;
use super::{Gradients, Network};

impl Network {
    /// A dense layer's backward pass for one output group: its gradients into `gradients`, and
    /// dx into `d_x` when given.
    #[allow(clippy::too_many_arguments)]
    pub(super) fn dense_backward(
        &self,
        tensors: &Tensors,
        steps: &[DenseStep],
        id: usize,
        x: View<'_>,
        d_y: &[f32],
        group: usize,
        d_x: Option<(&mut [f32], usize, Write<'_>)>,
        gemm: &mut Gemm,
        gradients: &mut Gradients,
    ) {
        let rows = x.shape().0;
        let d_y = View::rows(d_y, rows, self.layers[id].groups[group].len());
        self.dense_backward_view(tensors, steps, id, x, d_y, group, d_x, gemm, gradients)
    }

    #[allow(clippy::too_many_arguments)]
    pub(super) fn dense_backward_view(
        &self,
        tensors: &Tensors,
        steps: &[DenseStep],
        id: usize,
        x: View<'_>,
        d_y: View<'_>,
        group: usize,
        d_x: Option<(&mut [f32], usize, Write<'_>)>,
        gemm: &mut Gemm,
        gradients: &mut Gradients,
    ) {
        let layer = &self.layers[id];
        let columns = layer.groups[group].clone();
        let rows = x.shape().0;
        assert_eq!(d_y.shape(), (rows, columns.len()), "dy of group {group}");
        let d_y_group = d_y;
        if layer.trains() {
            let (d_w, d_bias) = gradients.dense(layer, id);
            weight_gradient(layer, group, x, d_y_group, d_w, d_bias, gemm);
        }
        if let Some((d_x, stride, write)) = d_x {
            debug_assert_eq!(d_y_group.shape(), (rows, columns.len()));
            steps[id].backward_input(layer, tensors, group, d_y_group, d_x, stride, write, gemm);
        }
    }
}
