#version 330
// A soft vertical gradient with a vignette: a quiet room behind the speaker.
in vec2 v_uv;
out vec4 f_color;
void main() {
    vec3 top = vec3(0.58, 0.62, 0.66);
    vec3 bottom = vec3(0.36, 0.38, 0.42);
    vec3 c = mix(bottom, top, v_uv.y);
    float r = length(v_uv - vec2(0.5, 0.55));
    c *= 1.0 - 0.35 * r * r;
    f_color = vec4(c, 1.0);
}
