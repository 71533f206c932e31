// Shared by the lit programs: Blinn-Phong with one directional light and a hemisphere ambient.
// The viewer is taken at infinity for the highlight (one half vector per frame, computed on the
// CPU): on a software rasteriser every per-fragment normalize and pow shows in the frame time.
uniform vec3 light_direction_view;  // unit vector towards the light, view space
uniform vec3 halfway_view;          // normalize(light + towards the camera), view space
uniform vec3 up_view;               // world +y in view space

vec3 shade(vec3 albedo, vec3 normal) {
    float diffuse = max(dot(normal, light_direction_view), 0.0);
    float h = max(dot(normal, halfway_view), 0.0);
    float h4 = (h * h) * (h * h);
    float h16 = (h4 * h4) * (h4 * h4);
    float specular = diffuse > 0.0 ? h16 * h16 * h16 : 0.0;  // h^48
    // Sky above, warm bounce light below: shapes read even where the sun does not reach.
    float sky = 0.5 + 0.5 * dot(normal, up_view);
    vec3 ambient = mix(vec3(0.16, 0.14, 0.12), vec3(0.34, 0.37, 0.42), sky);
    return albedo * (ambient + 0.8 * diffuse) + 0.3 * specular;
}
