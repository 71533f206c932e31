// The ground: a checkered plane that darkens where the shadow texture says, fading into the sky.
// Its lighting is one constant (a flat plane under a directional light), so the fragment work
// that covers most of the screen stays minimal.
#ifdef VERTEX
in vec2 corner;      // (+-1, +-1)
uniform mat4 view;
uniform mat4 projection;
uniform vec4 ground;  // x0, z0, 1/width, 1/depth
uniform float ground_y;
out vec3 v_world;
void main() {
    vec2 size = 1.0 / ground.zw;
    vec2 xz = ground.xy + (0.5 * corner + 0.5) * size;
    v_world = vec3(xz.x, ground_y, xz.y);
    gl_Position = projection * view * vec4(v_world, 1.0);
}
#endif
#ifdef FRAGMENT
in vec3 v_world;
uniform vec4 ground;
uniform float tile;   // checker square size, m
uniform vec3 sky;
uniform sampler2D shadow_texture;
uniform vec3 light;   // the plane's Blinn-Phong diffuse + ambient factor (constant: it is flat)
out vec4 fragment;
void main() {
    vec2 cell = floor(v_world.xz / tile);
    float checker = mod(cell.x + cell.y, 2.0);
    vec3 albedo = mix(vec3(0.56, 0.55, 0.52), vec3(0.64, 0.63, 0.60), checker);
    vec2 uv = (v_world.xz - ground.xy) * ground.zw;
    float shadow = texture(shadow_texture, uv).r;
    vec3 lit = albedo * light * (1.0 - shadow);
    // Fade to the sky towards the rim of the plane so it has no hard edge.
    float rim = length(uv - 0.5) * 2.0;
    fragment = vec4(mix(lit, sky, smoothstep(0.6, 1.0, rim)), 1.0);
}
#endif
