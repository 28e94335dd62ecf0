// Linear indices for dispatches folded into two dimensions (at most 65 535 groups per axis).

fn group_index(wg: vec3<u32>, num_wg: vec3<u32>) -> u32 {
    return wg.x + wg.y * num_wg.x;
}

fn thread_index(wg: vec3<u32>, num_wg: vec3<u32>, lid: u32) -> u32 {
    return group_index(wg, num_wg) * WORKGROUP_SIZE + lid;
}
