// Per-zone removal counts, after the four step counters of `counters` (which the including
// module binds): zone number z's causes at 4 + 3 z + cause (REMOVAL_OUTSIDE, _NON_FINITE,
// _BAKED); numbers from ZONE_COUNTED on count under 0. Twin of `ZoneRemovals` and `zone_place`
// in layout.rs.
fn count_zone_removal(tag: u32, cause: u32) {
    var zone = tag & ((1u << TAG_ZONE_BITS) - 1u);
    if zone >= ZONE_COUNTED {
        zone = 0u;
    }
    atomicAdd(&counters[4u + 3u * zone + cause], 1u);
}
