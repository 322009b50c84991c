#version 330
// Skin lighting: a soft key light from above the camera, two equal fill
// lights left and right (so a symmetric face renders symmetric), a rim light
// and a hemisphere ambient; textures are sRGB, lighting happens in linear light.
uniform sampler2D u_texture;
uniform vec3 u_eye;
uniform vec3 u_key_dir;
in vec3 v_position;
in vec3 v_normal;
in vec2 v_uv;
in vec2 v_material;
out vec4 f_color;

// gamma 2 instead of 2.2: the same look, and much cheaper on a CPU rasteriser
vec3 to_linear(vec3 c) { return c * c; }
vec3 to_srgb(vec3 c) { return sqrt(clamp(c, 0.0, 1.0)); }

void main() {
    vec3 n = normalize(v_normal);
    vec3 view = normalize(u_eye - v_position);
    if (dot(n, view) < 0.0) n = -n;  // open surfaces (lids, mouth) are seen from both sides
    vec3 albedo = to_linear(texture(u_texture, v_uv).rgb);
    float occlusion = v_material.x;
    float spec_strength = v_material.y;

    vec3 key = normalize(u_key_dir);
    vec3 fill_l = normalize(vec3(-0.9, 0.1, 0.6));
    vec3 fill_r = normalize(vec3(0.9, 0.1, 0.6));
    float wrap = 0.25;  // light wrapping round the skin's curvature
    float k = max((dot(n, key) + wrap) / (1.0 + wrap), 0.0);
    float f = 0.5 * max(dot(n, fill_l), 0.0) + 0.5 * max(dot(n, fill_r), 0.0);
    float hemi = 0.5 + 0.5 * n.y;
    vec3 ambient = mix(vec3(0.16, 0.14, 0.14), vec3(0.26, 0.27, 0.30), hemi);
    vec3 diffuse = albedo * (vec3(1.0, 0.97, 0.93) * 0.72 * k + vec3(0.75, 0.8, 0.9) * 0.3 * f + ambient);
    vec3 h = normalize(key + view);
    // shiny parts have small, sharp highlights (the eyes' glint), skin a broad sheen
    float shininess = mix(16.0, 400.0, spec_strength * spec_strength);
    float spec = pow(max(dot(n, h), 0.0), shininess) * spec_strength * 0.6;
    float rim = pow(1.0 - max(dot(n, view), 0.0), 3.0) * 0.12;
    vec3 color = (diffuse + vec3(spec) + vec3(rim) * albedo) * occlusion;
    f_color = vec4(to_srgb(color), 1.0);
}
