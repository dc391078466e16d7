// Inline SVG icons (no icon font or emoji: headless and minimal systems often lack both).

const svg = (body) => `<svg viewBox="0 0 16 16" width="14" height="14" aria-hidden="true" focusable="false">${body}</svg>`;

export const ICONS = {
  lockClosed: svg('<rect x="3" y="7" width="10" height="8" rx="1.5" fill="currentColor"/><path d="M5 7V5a3 3 0 0 1 6 0v2" fill="none" stroke="currentColor" stroke-width="1.8"/>'),
  lockOpen: svg('<rect x="3" y="7" width="10" height="8" rx="1.5" fill="none" stroke="currentColor" stroke-width="1.4"/><path d="M5 7V5a3 3 0 0 1 5.8-1" fill="none" stroke="currentColor" stroke-width="1.4"/>'),
  play: svg('<path d="M4 2.5v11l9-5.5z" fill="currentColor"/>'),
  pause: svg('<rect x="3.5" y="2.5" width="3" height="11" fill="currentColor"/><rect x="9.5" y="2.5" width="3" height="11" fill="currentColor"/>'),
};
