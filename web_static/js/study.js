// The study page (spec server-and-study §4.3): asks the server for the participant's current
// stage and shows it — consent, questions, instructions, the quiz, the practice and main rounds
// (through /ws with the round's key), the final questions, the completion code — and offers
// withdrawal everywhere. The page never learns which partner it plays with: the server sends
// none of that.
import { loadSprites } from './render.js';
import { GameView } from './game_view.js';

const $ = (id) => document.getElementById(id);
let current = null; // the last /api/participant answer
let sprites = null;
let view = null;
let ws = null;

function el(tag, props = {}, ...children) {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(props)) {
    if (k === 'text') e.textContent = v;
    else if (k === 'on') for (const [ev, fn] of Object.entries(v)) e.addEventListener(ev, fn);
    else e.setAttribute(k, v);
  }
  for (const c of children) if (c) e.appendChild(c);
  return e;
}

// A small, safe Markdown subset: "# " headings, paragraphs, **bold**, *italic*. Text only.
function markdown(text) {
  const out = document.createDocumentFragment();
  for (const block of text.split(/\n\s*\n/)) {
    const t = block.trim();
    if (!t) continue;
    const m = /^(#+)\s+(.*)$/s.exec(t);
    const node = m ? el(`h${Math.min(3, m[1].length + 1)}`) : el('p');
    const body = m ? m[2] : t.replace(/\n/g, ' ');
    for (const part of body.split(/(\*\*[^*]+\*\*|\*[^*]+\*)/)) {
      if (part.startsWith('**') && part.endsWith('**') && part.length > 4) node.appendChild(el('strong', { text: part.slice(2, -2) }));
      else if (part.startsWith('*') && part.endsWith('*') && part.length > 2) node.appendChild(el('em', { text: part.slice(1, -1) }));
      else node.appendChild(document.createTextNode(part));
    }
    out.appendChild(node);
  }
  return out;
}

async function api(path, body) {
  const opts = { method: body === undefined ? 'GET' : 'POST', headers: {}, credentials: 'same-origin' };
  if (body !== undefined) {
    opts.headers['Content-Type'] = 'application/json';
    opts.headers['X-CSRF-Token'] = current ? current.csrf : '';
    opts.body = JSON.stringify(body);
  }
  const r = await fetch(path, opts);
  let data = null;
  try { data = await r.json(); } catch (e) { data = null; }
  return { status: r.status, data };
}

function page(...children) {
  $('game').hidden = true;
  $('withdraw').hidden = true;
  const p = $('page');
  p.hidden = false;
  p.replaceChildren(...children.filter(Boolean));
  window.scrollTo(0, 0);
}

function showError(text) {
  page(el('h2', { text: 'Something went wrong' }), el('p', { text }),
    el('button', { text: 'Try again', on: { click: () => refresh() } }));
}

async function refresh() {
  const r = await api('/api/participant');
  if (r.status !== 200) {
    page(el('h2', { text: 'Please open the study link again' }),
      el('p', { text: (r.data && r.data.error) || 'Your session was not found.' }));
    return;
  }
  current = r.data;
  $('study-title').textContent = current.study.title;
  document.title = current.study.title;
  const s = current.stage;
  $('progress').textContent = s === 'round' ? `Round ${current.round} of ${current.study.main_rounds}` : (s === 'practice' ? 'Practice round' : '');
  $('withdraw-link').hidden = s === 'done' || s === 'ended';
  if (s === 'consent') return consent();
  if (s === 'instructions') return instructions(0);
  if (s === 'background' || s === 'final' || s === 'post_round' || s === 'quiz') return questions();
  if (s === 'practice' || s === 'round') return beforeRound();
  if (s === 'done') return done();
  return ended();
}

function consent() {
  page(markdown(current.consent),
    el('p', {}, el('button', { id: 'agree', text: 'I agree', on: { click: () => answerConsent(true) } }),
      document.createTextNode(' '),
      el('button', { id: 'disagree', text: 'I do not agree', on: { click: () => answerConsent(false) } })));
}

async function answerConsent(agree) {
  const r = await api('/api/participant/consent', { agree });
  if (r.status !== 200) return showError((r.data && r.data.error) || 'The answer was not saved.');
  return refresh();
}

function instructions(i, note) {
  const pages = current.pages;
  const p = pages[i];
  const nav = el('p', {},
    i > 0 ? el('button', { text: 'Back', on: { click: () => instructions(i - 1) } }) : null,
    document.createTextNode(' '),
    i + 1 < pages.length
      ? el('button', { id: 'next', text: 'Next', on: { click: () => instructions(i + 1) } })
      : el('button', { id: 'next', text: 'Continue', on: { click: finishInstructions } }));
  page(note ? el('p', { class: 'note', text: note }) : null, el('h2', { text: p.title }),
    ...p.text.split(/\n\s*\n/).map((t) => el('p', { text: t })),
    p.image ? el('img', { src: p.image, alt: p.title, class: 'instruction' }) : null,
    el('p', { class: 'muted', text: `Page ${i + 1} of ${pages.length}` }), nav);
}

async function finishInstructions() {
  const r = await api('/api/participant/answers', { page: 'instructions', answers: {} });
  if (r.status !== 200) return showError((r.data && r.data.error) || 'Could not continue.');
  return refresh();
}

function questionField(q) {
  const box = el('fieldset', { class: 'question', 'data-id': q.id }, el('legend', { text: q.text + (q.required ? '' : ' (optional)') }));
  if (q.type === 'choice' || q.type === 'likert') {
    q.choices.forEach((c, k) => {
      const id = `${q.id}-${k}`;
      box.appendChild(el('label', { for: id }, el('input', { type: 'radio', name: q.id, id, value: c }), document.createTextNode(` ${c}`)));
    });
  } else if (q.type === 'number') {
    box.appendChild(el('input', { type: 'number', name: q.id, min: String(q.min), max: String(q.max), step: 'any' }));
  } else {
    box.appendChild(el('textarea', { name: q.id, maxlength: String(q.max_chars), rows: '3', cols: '50' }));
  }
  return box;
}

function questions(message) {
  const s = current.stage;
  const titles = { background: 'A few questions about you', final: 'Last questions', post_round: 'About this round', quiz: 'Check your understanding' };
  const form = el('form', { id: 'questions' }, ...current.questions.map(questionField),
    el('p', {}, el('button', { type: 'submit', id: 'submit', text: 'Continue' })));
  form.addEventListener('submit', async (e) => {
    e.preventDefault();
    const answers = {};
    for (const q of current.questions) {
      if (q.type === 'choice' || q.type === 'likert') {
        const chosen = form.querySelector(`input[name="${q.id}"]:checked`);
        if (chosen) answers[q.id] = chosen.value;
      } else if (q.type === 'number') {
        const v = form.querySelector(`input[name="${q.id}"]`).value;
        if (v !== '') answers[q.id] = Number(v);
      } else {
        const v = form.querySelector(`textarea[name="${q.id}"]`).value;
        if (v !== '' || q.required) answers[q.id] = v;
      }
    }
    const missing = current.questions.filter((q) => q.required && (answers[q.id] === undefined || answers[q.id] === ''));
    if (missing.length) return questions('Please answer every question that is not marked optional.');
    const r = await api('/api/participant/answers', { page: s, answers });
    if (r.status !== 200) return showError((r.data && r.data.error) || 'The answers were not saved.');
    if (r.data && r.data.ok === false) {
      // A wrong quiz answer: the instruction page again, then the quiz.
      const again = await api('/api/participant');
      current = again.data;
      if (current.stage !== 'quiz') return refresh();
      return quizReview(r.data.show_page);
    }
    return refresh();
  });
  page(el('h2', { text: titles[s] || 'Questions' }),
    s === 'quiz' ? el('p', { class: 'muted', text: `Attempt ${current.quiz_attempt} of ${current.quiz_attempts}` }) : null,
    message ? el('p', { class: 'note', text: message }) : null, form);
}

function quizReview(pageIndex) {
  // The instruction page of the first wrong answer again, then the questions.
  const p = current.pages[Math.max(0, Math.min(current.pages.length - 1, pageIndex || 0))];
  page(el('p', { class: 'note', text: 'Some answers were not right. Please read this again, then try the questions once more.' }),
    el('h2', { text: p.title }), ...p.text.split(/\n\s*\n/).map((t) => el('p', { text: t })),
    p.image ? el('img', { src: p.image, alt: p.title, class: 'instruction' }) : null,
    el('p', {}, el('button', { id: 'retry', text: 'Try the questions again', on: { click: () => questions() } })));
}

function beforeRound() {
  const play = current.play;
  const title = play.kind === 'practice' ? 'Practice round' : `Round ${play.number} of ${play.of}`;
  const last = current.last_score;
  page(el('h2', { text: title }),
    last && (play.kind === 'main' ? (play.number > 1 || last.kind === 'practice') : false)
      ? el('p', { class: 'result', text: `Last round your team served ${last.soups} soup${last.soups === 1 ? '' : 's'} (score ${last.score}).` }) : null,
    play.repeat ? el('p', { class: 'note', text: play.kind === 'practice' ? 'Let us try the practice round once more: serve at least one soup.' : 'The last attempt at this round was interrupted; it starts again.' }) : null,
    el('p', { text: `Kitchen: ${play.layout_title}. ${play.rule}` }),
    el('p', { text: `The round lasts ${Math.round(play.seconds)} seconds. Your partner is an AI chef (green hat). Serve as many soups as you can together.` }),
    el('p', {}, el('button', { id: 'start', text: 'Start the round', on: { click: startRound } })));
}

async function startRound() {
  page(el('p', { text: 'Starting…' }));
  let r = await api('/api/participant/round', {});
  for (let tries = 0; r.status === 503 && tries < 60; tries += 1) {
    page(el('p', { text: r.data && r.data.waiting === 'capacity' ? 'The server is busy; waiting for a free place…' : 'Starting…' }));
    await new Promise((res) => setTimeout(res, 2000));
    r = await api('/api/participant/round', {});
  }
  if (r.status !== 200) return showError((r.data && r.data.error) || 'The round could not start.');
  connect(r.data);
}

function connect(ticket) {
  $('page').hidden = true;
  $('game').hidden = false;
  const proto = window.location.protocol === 'https:' ? 'wss' : 'ws';
  ws = new WebSocket(`${proto}://${window.location.host}/ws`);
  let finished = false;
  const send = (msg) => { if (ws && ws.readyState === WebSocket.OPEN) ws.send(JSON.stringify(msg)); };
  if (!view) {
    view = new GameView(sprites, {
      board: $('board'), countdown: $('countdown'), overlay: $('overlay'), timeLeft: $('time-left'),
      score: $('score'), orders: $('orders'), bonusOrders: $('bonus-orders'), bonusRow: $('bonus-row'), you: $('you'),
    }, send, (t) => { $('status').textContent = t; });
  }
  view.send = send;
  ws.onopen = () => send({ type: 'hello', protocol: 1, client: 'browser', role: 'player' });
  ws.onmessage = (ev) => {
    const msg = JSON.parse(ev.data);
    if (msg.type === 'welcome') send({ type: 'join', game_id: ticket.game_id, key: ticket.key });
    else if (msg.type === 'game_start') view.start(msg, Math.max(200, window.innerWidth - 40), Math.max(200, window.innerHeight - 240));
    else if (msg.type === 'state') view.onState(msg);
    else if (msg.type === 'paused') view.pause('Paused');
    else if (msg.type === 'game_over') {
      finished = true;
      view.end(msg.reason === 'horizon' ? `Time is up! Score: ${msg.score}` : 'The round was interrupted.');
      setTimeout(() => { ws.close(); refresh(); }, 1500);
    } else if (msg.type === 'error' && msg.fatal) {
      $('status').textContent = msg.message;
    }
  };
  ws.onclose = () => {
    if (finished) return;
    // Dropped: the server pauses the round; join again with the same key.
    $('status').textContent = 'Connection lost; reconnecting…';
    setTimeout(async () => {
      const again = await api('/api/participant/round', {});
      if (again.status === 200) connect(again.data);
      else refresh();
    }, 1000);
  };
}

function focusEvent(kind) {
  if (ws && ws.readyState === WebSocket.OPEN && view && view.game && !view.over)
    ws.send(JSON.stringify({ type: 'client_event', kind, client_ms: Date.now() }));
}

async function done() {
  const r = await api('/api/participant/completion');
  if (r.status !== 200) return showError('Your completion code is not ready yet; please try again in a moment.');
  page(el('h2', { text: 'Thank you!' }), el('p', { text: 'You have completed the study. Your completion code is:' }),
    el('p', { class: 'code', id: 'completion-code', text: r.data.code }),
    el('p', { text: 'You will be sent back to Prolific in 5 seconds.' }),
    el('p', {}, el('a', { href: r.data.redirect_url, id: 'redirect', text: 'Go back to Prolific now' })));
  setTimeout(() => { window.location.href = r.data.redirect_url; }, 5000);
}

function ended() {
  page(el('h2', { text: 'The study has ended' }), el('p', { text: current.message || '' }),
    current.code ? el('p', {}, document.createTextNode('Code: '), el('span', { class: 'code', text: current.code })) : null);
}

function showWithdraw() {
  $('withdraw').hidden = false;
  $('withdraw').scrollIntoView();
}

async function withdraw(deleteData) {
  if (ws) { ws.onclose = null; ws.close(); }
  const r = await api('/api/participant/withdraw', { delete_data: deleteData });
  if (r.status !== 200) return showError((r.data && r.data.error) || 'The withdrawal was not saved.');
  return refresh();
}

// Read-only view for tests.
window.goatDebug = {
  get stage() { return current ? current.stage : null; },
  get state() { return view ? view.state : null; },
  get game() { return view ? view.game : null; },
  get over() { return view ? view.over : false; },
};

async function main() {
  // The sprites, retried: a busy server may refuse a connection now and then.
  for (let tries = 0; ; tries += 1) {
    try {
      sprites = await loadSprites();
      break;
    } catch (e) {
      if (tries >= 4) throw e;
      await new Promise((res) => setTimeout(res, 500 * (tries + 1)));
    }
  }
  $('withdraw-link').addEventListener('click', (e) => { e.preventDefault(); showWithdraw(); });
  $('withdraw-keep').addEventListener('click', () => withdraw(false));
  $('withdraw-delete').addEventListener('click', () => withdraw(true));
  $('withdraw-cancel').addEventListener('click', () => { $('withdraw').hidden = true; });
  window.addEventListener('blur', () => focusEvent('blur'));
  window.addEventListener('focus', () => focusEvent('focus'));
  document.addEventListener('visibilitychange', () => focusEvent(document.hidden ? 'hidden' : 'visible'));
  await refresh();
}

main().catch((err) => showError(err.message));
