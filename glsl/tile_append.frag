#version 450
// Conservative coverage, built by hand (llvmpipe has no conservative-raster extension): the
// primitive drawn covers the whole tile box, and this shader keeps a tile only if the projected
// triangle overlaps the tile square widened by `slack` (separating axes: the square's two axes
// and the triangle's three edge normals; exact for slivers and degenerate triangles alike).
// Kept (tile, triangle) pairs are appended with one atomic per fragment (tile_common.glsl).
#pragma include "tile_common.glsl"

flat in vec2 pa;
flat in vec2 pb;
flat in vec2 pc;
flat in vec2 slack;
flat in uint tri_id;
flat in int dir;

void main() {
    ivec2 tile = ivec2(gl_FragCoord.xy) - atlas_offset(dir - dir_base);
    if (any(lessThan(tile, ivec2(0))) || any(greaterThanEqual(tile, ivec2(n)))) discard;
    if (!overlaps(tile, pa, pb, pc, slack)) discard;
    append(dir, tile, tri_id);
}
