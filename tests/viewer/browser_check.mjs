// Opens qdslam's browser view in Debian's headless Chromium (puppeteer-core) and samples, every
// --period ms, what the page shows: the number of non-background pixels of the 3D canvas, the
// state text, and what the page counted (window.qdslamView). Prints {"event":"connected"} on a line
// of its own once the page's WebSocket is open, and at the end one JSON object on a line:
//   {samples: [{t_ms, drawn_pixels, state, finished, dense_points_drawn, messages, poses, frames}],
//    errors: [page errors], clicked: {command, reply}}
// Exit 0 when the page loaded and was sampled; 1 on a page error or when the page never connected;
// 2 on bad usage. Ends by itself: after --duration seconds, or --after-finished samples after the
// page showed "exploration finished".
//
// Usage: node browser_check.mjs --url URL [--duration S] [--period MS] [--after-finished N]
//        [--click COMMAND] [--screenshot FILE] [--chromium PATH]
import puppeteer from 'puppeteer-core';

function parseArgs(argv) {
  const a =
      {url: '', duration: 60, period: 500, afterFinished: 4, click: '', screenshot: '', chromium: '/usr/bin/chromium'};
  for (let i = 2; i < argv.length; ++i) {
    const k = argv[i], v = argv[i + 1];
    if (k === '--url')
      a.url = v;
    else if (k === '--duration')
      a.duration = Number(v);
    else if (k === '--period')
      a.period = Number(v);
    else if (k === '--after-finished')
      a.afterFinished = Number(v);
    else if (k === '--click')
      a.click = v;
    else if (k === '--screenshot')
      a.screenshot = v;
    else if (k === '--chromium')
      a.chromium = v;
    else {
      console.error(`browser_check: unknown argument ${k}`);
      process.exit(2);
    }
    ++i;
  }
  if (!a.url) {
    console.error('browser_check: --url is required');
    process.exit(2);
  }
  return a;
}

const args = parseArgs(process.argv);
const result = {
  samples: [],
  errors: [],
  clicked: null
};
const browser = await puppeteer.launch({
  executablePath: args.chromium,
  headless: true,
  // WebGL without a GPU: SwiftShader. --no-sandbox: the tests run as root in a network namespace.
  args: [
    '--no-sandbox', '--disable-gpu', '--enable-unsafe-swiftshader', '--use-angle=swiftshader', '--window-size=1280,800'
  ],
});
const stopAt = Date.now() + args.duration * 1000;
let status = 0;
try {
  const page = await browser.newPage();
  page.on('pageerror', (e) => result.errors.push(e.message));
  await page.setViewport({width: 1280, height: 800});
  // The server may still be starting (a sanitizer build starts slowly): retry until it listens.
  for (;;) {
    try {
      await page.goto(args.url, {waitUntil: 'load', timeout: 30000});
      break;
    } catch (e) {
      if (!String(e).includes('ERR_CONNECTION_REFUSED') || Date.now() > stopAt) throw e;
      await new Promise((r) => setTimeout(r, 250));
    }
  }
  const t0 = Date.now();
  let finishedSamples = 0, announced = false;
  while (Date.now() < stopAt) {
    const s = await page.evaluate(() => {
      const gl = document.querySelector('#scene canvas');
      const c = document.createElement('canvas');
      c.width = gl.width;
      c.height = gl.height;
      const ctx = c.getContext('2d');
      ctx.drawImage(gl, 0, 0);
      const d = ctx.getImageData(0, 0, c.width, c.height).data;
      // The clear colour is #101418; anything else was drawn.
      let drawn = 0;
      for (let i = 0; i < d.length; i += 4)
        if (Math.abs(d[i] - 0x10) + Math.abs(d[i + 1] - 0x14) + Math.abs(d[i + 2] - 0x18) > 24) ++drawn;
      const v = window.qdslamView;
      return {
        drawn_pixels: drawn,
        state: document.getElementById('state').textContent,
        finished: v.exploration_finished,
        connected: v.connected,
        dense_points_drawn: v.dense_points_drawn,
        messages: v.messages,
        poses: v.poses,
        frames: v.frames,
        features: v.features,
        keyframes: v.keyframes,
        dense_ms: v.dense_ms,
        dense_drawn_ms: v.dense_drawn_ms,
        sparse_points_drawn: v.sparse_points_drawn,
        commands: v.hello ? v.hello.commands.map((x) => x.name) : []
      };
    });
    s.t_ms = Date.now() - t0;
    result.samples.push(s);
    // A line of its own as soon as the page is connected: the caller may start the sweep then.
    if (s.connected && !announced) {
      announced = true;
      console.log(JSON.stringify({event: 'connected', t_ms: s.t_ms}));
    }
    if (args.click && !result.clicked && s.commands.includes(args.click)) {
      // The button's own click handler, not a click at its coordinates: the panel's layout moves
      // while frames and status arrive, and a mouse click could land on another button.
      await page.$eval(`button[data-command="${args.click}"]`, (b) => b.click());
      const reply =
          await page.waitForFunction(() => document.querySelector('#replies li')?.textContent, {timeout: 30000})
              .then((h) => h.jsonValue());
      result.clicked = {command: args.click, reply};
    }
    if (s.finished && ++finishedSamples > args.afterFinished) break;
    await new Promise((r) => setTimeout(r, args.period));
  }
  if (args.screenshot) await page.screenshot({path: args.screenshot});
  if (!result.samples.some((s) => s.connected)) {
    result.errors.push('the page never connected to /ws');
  }
  if (result.errors.length) status = 1;
} catch (e) {
  result.errors.push(String(e));
  status = 1;
} finally {
  await browser.close();
}
// Exit only once the line is written: stdout on a pipe is asynchronous, and process.exit() right
// after a large write cuts it short.
process.stdout.write(JSON.stringify(result) + '\n', () => process.exit(status));
