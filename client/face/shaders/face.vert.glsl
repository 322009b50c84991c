#version 330
// The face: positions and normals change every frame, uv and material never.
uniform mat4 u_view_projection;
in vec3 in_position;
in vec3 in_normal;
in vec2 in_uv;
in vec2 in_material;  // ambient occlusion, specular strength
out vec3 v_position;
out vec3 v_normal;
out vec2 v_uv;
out vec2 v_material;

void main() {
    v_position = in_position;
    v_normal = in_normal;
    v_uv = in_uv;
    v_material = in_material;
    gl_Position = u_view_projection * vec4(in_position, 1.0);
}
