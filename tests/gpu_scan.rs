//! The multi-level prefix scan against a CPU exclusive scan.

use bevy_avalanche::compute::read_buffer_blocking;
use bevy_avalanche::compute::scan::PrefixScan;
use wgpu::util::DeviceExt;

use crate::common::{Rng, gpu};

#[test]
fn exclusive_scan_matches_the_cpu_at_every_level_count() {
    let g = gpu();
    let capacity = 4_200_000; // three levels (blocks of 2,048): 4,200,000 → 2,051 → 2
    let mut rng = Rng(21);
    let data: Vec<u32> = (0..capacity).map(|_| (rng.next_f32() * 8.0) as u32).collect();
    let buffer = g.device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
        label: None,
        contents: bytemuck::cast_slice(&data),
        usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC | wgpu::BufferUsages::COPY_DST,
    });
    let mut scan = PrefixScan::new(&g.device, &buffer, capacity as u32).expect("the scan compiles");
    for len in [1usize, 2047, 2048, 2049, 262_144, 262_145, 4_194_304, 4_194_305, 4_200_000] {
        g.queue.write_buffer(&buffer, 0, bytemuck::cast_slice(&data));
        scan.set_len(&g.queue, len as u32);
        let mut encoder = g.device.create_command_encoder(&Default::default());
        // A limit of 2 groups per dimension also folds these dispatches.
        scan.encode(&mut encoder.begin_compute_pass(&Default::default()), 2);
        g.queue.submit([encoder.finish()]);
        let got: Vec<u32> = bytemuck::pod_collect_to_vec(&read_buffer_blocking(&g.device, &g.queue, &buffer, capacity as u64 * 4).unwrap());
        let mut sum = 0;
        for i in 0..len {
            assert_eq!(got[i], sum, "len {len}, element {i}");
            sum += data[i];
        }
        assert_eq!(&got[len..], &data[len..], "len {len}: elements past the length are untouched");
    }
}
