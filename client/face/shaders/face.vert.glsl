#version 330
// The face: positions and normals change every frame, uv and material never.
// The head turns on its neck: u_head (a rotation about u_head_pivot) moves each vertex by its
// in_head weight (1 the head, 0 the torso, between on the neck); u_head_on = 0 leaves every
// vertex exactly where it is.
uniform mat4 u_view_projection;
uniform mat3 u_head;
uniform vec3 u_head_pivot;
uniform float u_head_on;
in vec3 in_position;
in vec3 in_normal;
in vec2 in_uv;
in vec2 in_material;  // ambient occlusion, specular strength
in float in_head;
out vec3 v_position;
out vec3 v_normal;
out vec2 v_uv;
out vec2 v_material;

void main() {
    float w = in_head * u_head_on;
    vec3 position = in_position + w * (u_head * (in_position - u_head_pivot) + u_head_pivot - in_position);
    v_position = position;
    v_normal = in_normal + w * (u_head * in_normal - in_normal);
    v_uv = in_uv;
    v_material = in_material;
    gl_Position = u_view_projection * vec4(position, 1.0);
}
