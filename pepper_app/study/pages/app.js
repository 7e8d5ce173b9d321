/* Tablet page logic, ES5 only (Pepper's tablet is an old Android WebView): tap a
   choice to select it, submit posts {"token", "answers"} as JSON to /answer; an
   error from the server is shown in #error, success goes to the thank-you page. */
(function () {
  "use strict";
  var answers = {};
  var i;
  for (i = 0; i < PAGE.items.length; i++) {
    answers[PAGE.items[i]] = null;
  }

  function hasClass(el, name) {
    return (" " + el.className + " ").indexOf(" " + name + " ") >= 0;
  }

  function select(el) {
    var item = el.getAttribute("data-item");
    var siblings = document.querySelectorAll(".choice[data-item='" + item + "']");
    var k;
    for (k = 0; k < siblings.length; k++) {
      siblings[k].className = siblings[k].className.replace(/\s*selected/g, "");
    }
    el.className += " selected";
    answers[item] = parseInt(el.getAttribute("data-value"), 10);
  }

  function showError(message) {
    document.getElementById("error").textContent = message;
  }

  function submit() {
    var missing = [];
    var k;
    for (k = 0; k < PAGE.items.length; k++) {
      if (answers[PAGE.items[k]] === null && PAGE.required) {
        missing.push(k + 1);
      }
    }
    if (missing.length) {
      showError("Please answer every question (missing: " + missing.join(", ") + ").");
      return;
    }
    var button = document.getElementById("submit");
    button.disabled = true;
    var xhr = new XMLHttpRequest();
    xhr.open("POST", "/answer", true);
    xhr.setRequestHeader("Content-Type", "application/json");
    xhr.onreadystatechange = function () {
      if (xhr.readyState !== 4) {
        return;
      }
      button.disabled = false;
      var reply = null;
      try {
        reply = JSON.parse(xhr.responseText);
      } catch (e) {
        reply = null;
      }
      if (xhr.status === 200) {
        window.location.href = "/thanks";
      } else {
        showError(reply && reply.error ? reply.error : "Could not save (HTTP " + xhr.status + ").");
      }
    };
    xhr.send(JSON.stringify({ token: PAGE.token, answers: answers }));
  }

  var choices = document.querySelectorAll(".choice");
  for (i = 0; i < choices.length; i++) {
    choices[i].onclick = function () { select(this); };
  }
  document.getElementById("submit").onclick = submit;
  window.pepperPage = { answers: answers, submit: submit, hasClass: hasClass };
})();
