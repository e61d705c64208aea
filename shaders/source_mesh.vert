#version 330
// One vertex per source-mesh vertex: its position is the geometry image sampled bilinearly
// at its place in the square (uv: u along columns, v along rows, both in [0, 1]), exactly as
// codec/source/connectivity.sample does on the CPU, plus the refinement that has arrived (offset).
// Normals are the triangles' own, in the fragment shader: texels around a vertex on the cut
// would light it from one side of the seam only.
uniform sampler2D positions;
uniform int size;
uniform mat4 view;
uniform mat4 projection;
in vec2 uv;
in vec3 offset;
out vec3 eye_position;
out vec3 eye_normal;

vec3 at(int row, int col) {
    return texelFetch(positions, ivec2(col, row), 0).xyz;
}

void main() {
    float x = uv.x * float(size - 1), y = uv.y * float(size - 1);
    int j0 = clamp(int(floor(x)), 0, max(size - 2, 0)), i0 = clamp(int(floor(y)), 0, max(size - 2, 0));
    int j1 = min(j0 + 1, size - 1), i1 = min(i0 + 1, size - 1);
    float fx = x - float(j0), fy = y - float(i0);
    vec3 p00 = at(i0, j0), p01 = at(i0, j1), p10 = at(i1, j0), p11 = at(i1, j1);
    vec3 p = mix(mix(p00, p01, fx), mix(p10, p11, fx), fy) + offset;
    eye_normal = vec3(0.0, 0.0, 1.0);  // unused: the fragment shader takes each triangle's own (flat_normals)
    vec4 e = view * vec4(p, 1.0);
    eye_position = e.xyz;
    gl_Position = projection * e;
}
