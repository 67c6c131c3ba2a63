"""The report template: escaped text, links only to files beside the page, nothing missing."""

import pytest

from gazelink import report


def page(**kw) -> report.Page:
    return report.Page(title="t <b>", **kw)


def test_text_from_data_is_escaped_and_numbers_align_right(tmp_path):
    (tmp_path / "a&b.png").write_bytes(b"\x89PNG")
    text = report.render(page(tables=(report.Table("<cap>", ("who", "ms"), (("<script>x</script>", "1.50"),)),),
                              images=(report.Image("a&b.png", 'say "hi"'),)))
    assert "<script>x" not in text and "&lt;script&gt;x&lt;/script&gt;" in text
    assert "<title>t &lt;b&gt;</title>" in text and "&lt;cap&gt;" in text
    assert '<td class="num">1.50</td>' in text
    assert 'src="a&amp;b.png"' in text and 'alt="say &quot;hi&quot;"' in text
    assert "http" not in text


@pytest.mark.parametrize("name", ["../x.png", "/etc/passwd", "sub/x.png", "https://example.org/x.png", ".hidden"])
def test_only_file_names_in_the_page_folder_are_linked(name):
    with pytest.raises(ValueError, match="not a file name in the page's folder"):
        report.render(page(images=(report.Image(name, "x"),)))


def test_write_refuses_a_page_whose_files_are_not_there(tmp_path):
    with pytest.raises(FileNotFoundError, match="v.webm"):
        report.write(tmp_path, page(videos=(report.Video("v.webm", "v"),)))
    assert not (tmp_path / "index.html").exists()
    (tmp_path / "v.webm").write_bytes(b"x")
    path = report.write(tmp_path, page(videos=(report.Video("v.webm", "v"),)))
    assert path == tmp_path / "index.html" and '<video src="v.webm"' in path.read_text()
