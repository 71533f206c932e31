// Triangle meshes (the cloth): a dynamic vertex buffer rewritten in place each frame.
#ifdef VERTEX
in vec3 position;    // m
in vec3 normal;      // unit, or zero when the scene gave none
uniform mat4 view;
uniform mat4 projection;
uniform int shadow_pass;
uniform vec4 ground;
uniform float ground_y;
uniform vec3 light_direction_world;
out vec3 v_position;
out vec3 v_normal;
out float v_height;
void main() {
    if (shadow_pass == 1) {
        float height = position.y - ground_y;
        vec2 flat_xz = position.xz - light_direction_world.xz * (height / light_direction_world.y);
        v_height = height;
        gl_Position = vec4((flat_xz - ground.xy) * ground.zw * 2.0 - 1.0, 0.0, 1.0);
        return;
    }
    vec4 position_view = view * vec4(position, 1.0);
    v_position = position_view.xyz;
    v_normal = mat3(view) * normal;
    gl_Position = projection * position_view;
}
#endif
#ifdef FRAGMENT
in vec3 v_position;
in vec3 v_normal;
in float v_height;
uniform int shadow_pass;
uniform int has_normals;
uniform int double_sided;
uniform vec3 color;
out vec4 fragment;
void main() {
    if (shadow_pass == 1) {
        fragment = vec4(0.6 / (1.0 + 0.5 * max(v_height, 0.0)));
        return;
    }
    // Without vertex normals the face normal comes from screen-space derivatives (flat shading).
    vec3 normal = has_normals == 1 ? normalize(v_normal) : normalize(cross(dFdx(v_position), dFdy(v_position)));
    vec3 to_eye = normalize(-v_position);
    if (double_sided == 1 && dot(normal, to_eye) < 0.0) normal = -normal;
    vec3 albedo = gl_FrontFacing || double_sided == 0 ? color : 0.8 * color;
    fragment = vec4(shade(albedo, normal, to_eye), 1.0);
}
#endif
