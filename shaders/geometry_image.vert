#version 330
// One vertex per geometry-image pixel: gl_VertexID = row * N + column. The position comes
// from the RGB32F texture, the normal from the neighbouring texels (central differences,
// one-sided at the border), so the index buffer alone says how pixels are joined.
uniform sampler2D positions;
uniform int size;
uniform mat4 view;
uniform mat4 projection;
out vec3 eye_position;
out vec3 eye_normal;

vec3 at(int row, int col) {
    return texelFetch(positions, ivec2(clamp(col, 0, size - 1), clamp(row, 0, size - 1)), 0).xyz;
}

void main() {
    int row = gl_VertexID / size, col = gl_VertexID % size;
    vec3 p = at(row, col);
    vec3 du = at(row, col + 1) - at(row, col - 1);
    vec3 dv = at(row + 1, col) - at(row - 1, col);
    vec3 n = cross(du, dv);
    float len = length(n);
    eye_normal = mat3(view) * (len > 0.0 ? n / len : vec3(0.0, 0.0, 1.0));
    vec4 e = view * vec4(p, 1.0);
    eye_position = e.xyz;
    gl_Position = projection * e;
}
