"""Debian's chromium as the lab's benches and the tests open the viewer page: headless, no tab
throttled, WebGL drawn by Mesa's llvmpipe.

A machine without a GPU still has to draw WebGL. Headless chromium does that with SwiftShader
unless told otherwise; Mesa's llvmpipe (Debian's libgl1-mesa-dri, reached by ANGLE's OpenGL
backend through libegl1) costs about half the CPU per frame of the viewer. Chromium keeps
llvmpipe on its software-rendering blocklist, so that is lifted, and the page is composited in
software: chromium's GL compositor on llvmpipe redraws the page with GL every frame and costs
more than SwiftShader. Lavapipe (ANGLE's Vulkan backend on Debian's mesa-vulkan-drivers 22.3)
gives no WebGL2 ("ES3 is blocklisted/disabled/unsupported by driver"). On a machine with a GPU,
"llvmpipe" draws with the GPU's own GL through EGL; only the compositing stays in software.
The figures: README.md, "Performance (browser viewer)".
"""

from __future__ import annotations

CHROMIUM = "/usr/bin/chromium"
# A tab is a visible window for a person; headless chromium would otherwise throttle the ones not in front.
UNTHROTTLED = ["--disable-background-timer-throttling", "--disable-renderer-backgrounding",
               "--disable-backgrounding-occluded-windows"]
GL_ARGS = {
    "llvmpipe": ["--use-gl=angle", "--use-angle=gl-egl", "--ignore-gpu-blocklist", "--disable-gpu-compositing"],
    "swiftshader": [],
}
DEFAULT_GL = "llvmpipe"

# The renderer the page's WebGL2 gets, as WEBGL_debug_renderer_info tells it (None: no WebGL2).
RENDERER_JS = """() => {
  const gl = document.createElement('canvas').getContext('webgl2');
  if (!gl) return null;
  const info = gl.getExtension('WEBGL_debug_renderer_info');
  const name = String(gl.getParameter(info ? info.UNMASKED_RENDERER_WEBGL : gl.RENDERER));
  gl.getExtension('WEBGL_lose_context')?.loseContext();
  return name;
}"""


def browser_args(gl: str = DEFAULT_GL) -> list[str]:
    """Chromium's command-line flags for the viewer with this GL (a key of `GL_ARGS`)."""
    return ["--no-sandbox", *UNTHROTTLED, *GL_ARGS[gl]]


def launch(playwright, gl: str = DEFAULT_GL):
    """Debian's chromium, headless, through a started Playwright (``sync_playwright()``'s)."""
    return playwright.chromium.launch(executable_path=CHROMIUM, args=browser_args(gl))


def webgl_renderer(page) -> str | None:
    """Which GL this page's WebGL2 draws with (e.g. "ANGLE (Mesa/X.org, llvmpipe ...)")."""
    return page.evaluate(RENDERER_JS)
