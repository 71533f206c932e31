// Axis-aligned boxes: a unit cube (solid, lit) or its twelve edges (wire), instanced by min/max.
#ifdef VERTEX
in vec3 unit;        // per vertex: cube corner in [0, 1]^3
in vec3 face_normal; // per vertex (solid only)
in vec3 low;         // per instance, m
in vec3 high;        // per instance, m
in vec3 color;       // per instance
uniform mat4 view;
uniform mat4 projection;
out vec3 v_normal;
out vec3 v_color;
void main() {
    vec4 position_view = view * vec4(mix(low, high, unit), 1.0);
    v_normal = mat3(view) * face_normal;
    v_color = color;
    gl_Position = projection * position_view;
}
#endif
#ifdef FRAGMENT
in vec3 v_normal;
in vec3 v_color;
uniform int wire;
out vec4 fragment;
void main() {
    fragment = wire == 1 ? vec4(v_color, 1.0) : vec4(shade(v_color, normalize(v_normal)), 1.0);
}
#endif
