// Spheres as ray-cast impostors writing their true depth.  The vertex stage only has to cover
// the sphere's silhouette: as one point sprite per sphere (POINTS, the cheapest primitive on a
// software rasteriser) or, when a sphere is too big for a sprite (QUADS defined), as an
// instanced quad.  The fragment stage casts the view ray through the pixel at the sphere.
#ifdef VERTEX
in vec3 center;      // m
in float radius;     // m
in vec3 color;
#ifdef QUADS
in vec2 corner;      // (+-1, +-1), per vertex
#endif
uniform mat4 view;
uniform mat4 projection;
uniform vec2 viewport_size;  // pixels
out vec3 v_center;   // view space
out float v_radius;
out vec3 v_color;
void main() {
    vec3 c = (view * vec4(center, 1.0)).xyz;
    float d2 = dot(c, c);
    // Perspective makes the silhouette wider than the radius at the centre's depth: by
    // d / sqrt(d^2 - r^2) towards the camera and by up to 1 / cos(angle off the view axis)
    // across it; the sprite is kept just that large (every extra pixel is a wasted fragment).
    float off_axis = sqrt(d2) / max(-c.z, 1e-6);
    float widen = 1.03 * off_axis * sqrt(d2 / max(d2 - radius * radius, 1e-6));
    v_center = c;
    v_radius = radius;
    v_color = color;
#ifdef QUADS
    gl_Position = projection * vec4(c + vec3(corner * radius * widen, 0.0), 1.0);
#else
    gl_Position = projection * vec4(c, 1.0);
    gl_PointSize = 2.0 * radius * widen * projection[1][1] * 0.5 * viewport_size.y / max(-c.z, 1e-6) + 1.0;
#endif
}
#endif
#ifdef FRAGMENT
in vec3 v_center;
in float v_radius;
in vec3 v_color;
uniform mat4 projection;
uniform vec2 viewport_size;
out vec4 fragment;
void main() {
    vec2 ndc = 2.0 * gl_FragCoord.xy / viewport_size - 1.0;
    vec3 direction = normalize(vec3(ndc.x / projection[0][0], ndc.y / projection[1][1], -1.0));
    float b = dot(direction, v_center);
    float discriminant = b * b - dot(v_center, v_center) + v_radius * v_radius;
    if (discriminant < 0.0) discard;
    vec3 hit = (b - sqrt(discriminant)) * direction;
    vec3 normal = (hit - v_center) / v_radius;
    vec4 clip = projection * vec4(hit, 1.0);
    gl_FragDepth = 0.5 * clip.z / clip.w + 0.5;
    fragment = vec4(shade(v_color, normal), 1.0);
}
#endif
