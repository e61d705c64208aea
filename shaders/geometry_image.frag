#version 330
// Blinn-Phong with a headlight (the light sits at the eye), lit from both sides; or the
// normal as a colour (mode 1), or flat white for wireframe (mode 2). The normal is the
// vertex shader's, or with flat_normals each triangle's own, from screen-space derivatives.
uniform int mode;
uniform bool flat_normals;  // the drawn triangle's own normal (the source mesh), not the interpolated one
in vec3 eye_position;
in vec3 eye_normal;
out vec4 colour;

void main() {
    vec3 n = flat_normals ? normalize(cross(dFdx(eye_position), dFdy(eye_position))) : normalize(eye_normal);
    if (mode == 1) {
        colour = vec4(0.5 * n + 0.5, 1.0);
        return;
    }
    if (mode == 2) {
        colour = vec4(0.9, 0.9, 0.9, 1.0);
        return;
    }
    vec3 to_eye = normalize(-eye_position);
    if (dot(n, to_eye) < 0.0) n = -n;
    float diffuse = max(dot(n, to_eye), 0.0);  // light direction = view direction
    float specular = pow(max(dot(n, to_eye), 0.0), 48.0);  // the half vector is the view vector too
    vec3 base = vec3(0.78, 0.72, 0.62);
    colour = vec4(base * (0.15 + 0.8 * diffuse) + vec3(0.25) * specular, 1.0);
}
