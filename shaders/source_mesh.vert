#version 330
// One vertex per source-mesh vertex, at the position the decoder gave it (the geometry image
// sampled at the vertex's place in the square, plus the refinement: ClipDecoder.decode_source).
// Normals are the triangles' own, in the fragment shader (flat_normals).
uniform mat4 view;
uniform mat4 projection;
in vec3 position;
out vec3 eye_position;
out vec3 eye_normal;

void main() {
    eye_normal = vec3(0.0, 0.0, 1.0);  // unused: the fragment shader takes each triangle's own (flat_normals)
    vec4 e = view * vec4(position, 1.0);
    eye_position = e.xyz;
    gl_Position = projection * e;
}
